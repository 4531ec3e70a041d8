#!/bin/sh
# `make toolchain`: the compilers and the emulator the C port is built and tested with,
# installed from Debian's packages when missing (idempotent; nothing is fetched when
# everything is there). Host: gcc (with its sanitizer runtimes). Cortex-M4:
# gcc-arm-none-eabi, libnewlib-arm-none-eabi (newlib and rdimon semihosting), and
# qemu-system-arm (the mps2-an386 board).
set -u
PACKAGES="gcc libc6-dev gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm"

installed() {
    dpkg-query -W -f='${Status}' "$1" 2>/dev/null | grep -q "install ok installed"
}

if ! command -v dpkg-query >/dev/null 2>&1; then
    for tool in gcc arm-none-eabi-gcc qemu-system-arm; do
        if ! command -v "$tool" >/dev/null 2>&1; then
            echo "error: $tool is missing and this is not a Debian system: install the" \
                 "equivalents of: $PACKAGES" >&2
            exit 1
        fi
    done
    exit 0
fi

missing=""
for p in $PACKAGES; do
    installed "$p" || missing="$missing $p"
done
[ -z "$missing" ] && exit 0

if [ "$(id -u)" != 0 ]; then
    echo "error: missing Debian packages:$missing; install them as root:" \
         "apt-get install -y --no-install-recommends$missing" >&2
    exit 1
fi
echo "make toolchain: installing$missing"
export DEBIAN_FRONTEND=noninteractive
# shellcheck disable=SC2086
if ! apt-get install -y -q --no-install-recommends $missing >/dev/null; then
    # A fresh machine may have no package lists yet.
    # shellcheck disable=SC2086
    apt-get update -q >/dev/null && apt-get install -y -q --no-install-recommends $missing >/dev/null || {
        echo "error: apt-get could not install$missing (see the messages above)" >&2
        exit 1
    }
fi
for p in $missing; do
    installed "$p" || { echo "error: package $p is still not installed" >&2; exit 1; }
done
