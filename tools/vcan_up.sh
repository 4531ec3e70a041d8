#!/bin/sh
# Create and bring up a SocketCAN vcan interface on a Linux host whose kernel has vcan
# (what `make vcan` runs). Idempotent. Usage: tools/vcan_up.sh [vcan0]
# Where the kernel has no CAN (containers, WSL2, some CI), use the UML guest instead:
#   python -m hil.uml check
set -eu
dev="${1:-vcan0}"
if [ "$(id -u)" -eq 0 ]; then sudo=""; else sudo="sudo"; fi
$sudo modprobe vcan
if ! ip link show dev "$dev" >/dev/null 2>&1; then
    $sudo ip link add dev "$dev" type vcan
fi
$sudo ip link set up "$dev"
ip -details link show dev "$dev"
