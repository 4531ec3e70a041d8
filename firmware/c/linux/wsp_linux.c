/*
 * wsp_linux.c - the C firmware as a Linux process on SocketCAN: wsp_hal.h on a raw CAN
 * socket, and the main loop of `python -m firmware` (firmware/process.py), with the
 * same command line, the same "firmware: ready" line, the same statistics file and
 * the same endings (SIGTERM/SIGINT, a bus error or a bus that goes away: the valves
 * commanded de-energised and one line saying why; a signal ends with status 0, the
 * rest with 1, bad arguments or a bus that cannot be opened with 2).
 *
 * Lockstep: poll() on the socket, every queued frame handed to the board, a tick on
 * each Sync with its Tick. Realtime: clock_nanosleep(TIMER_ABSTIME) to each absolute
 * deadline t0 + k * tick period on CLOCK_MONOTONIC, then every frame the kernel
 * received up to the deadline (its receive time stamp) into the latest-value buffers
 * (what a CAN controller's receive interrupt would have done meanwhile), then the
 * tick; with --rt-priority as SCHED_FIFO, or a warning and the normal policy without
 * the permission.
 *
 * The executable is built for one calibration (wsp_calibration.h, emitted by
 * `python -m firmware.board_c`); --pulses-per-rev must be the one it was built for,
 * --controller paper|adaptive the logic it was built with (off: any), and
 * --calibration is refused (build another: hil/firmwares.py does).
 *
 * --nvm FILE stands for the board's non-volatile memory (firmware/nvm.py's record,
 * wsp_board_nvm.h): read at start (missing, unreadable or corrupt: factors of 1, one
 * log line), written atomically (temporary file, fsync, rename) when the vehicle
 * stops and at every exit the process sees, as the Python process does.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <inttypes.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <poll.h>
#include <sched.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "wsp_board.h"
#include "wsp_board_facts.h"
#include "wsp_board_nvm.h"
#include "wsp_build.h"
#include "wsp_calibration.h"
#include "wsp_wire.h"

#define RCVBUF_BYTES (8 << 20)    /* as can_dbc.bus.enlarge_receive_buffer */
#define SEND_WAIT_MS 50           /* a full transmit queue: wait this long once */
#define LOCKSTEP_POLL_MS 100
#define JITTER_MAX (1u << 20)     /* ticks of jitter kept for the statistics */

static volatile sig_atomic_t stop_signal;
/* A refused frame is counted and remembered in last_error (the exit status is then 1,
 * as in the Python process) but does not stop the loop; a bus that went away, a
 * failed receive or a signal do. */
static int receive_failed;
static int can_fd = -1;
static char last_error[256];
static uint8_t valves_now;
static uint8_t pulses_now[WSP_N_BOGIES];

static wsp_board_t board;
static uint32_t fault_log_tick[WSP_FAULT_LOG_MAX];
static uint32_t fault_log_bits[WSP_FAULT_LOG_MAX];
static unsigned fault_log_n;
static uint32_t jitter_us[JITTER_MAX];
static unsigned jitter_n;
static const char *nvm_path;
static unsigned nvm_saves;
static char nvm_error[300];
static char nvm_detail[300];

/* ---------------------------------------------------------------- the NVM file */

static uint8_t nvm_load(void)
{
    static uint8_t record[4 * WSP_NVM_RECORD_BYTES];
    if (nvm_path == NULL) {
        snprintf(nvm_detail, sizeof nvm_detail, "no NVM file given");
        return wsp_board_power_up(&board, WSP_NVM_NO_NVM, NULL, 0);
    }
    FILE *f = fopen(nvm_path, "rb");
    if (f == NULL) {
        int e = errno;
        snprintf(nvm_detail, sizeof nvm_detail, "%s: %s", nvm_path,
                 e == ENOENT ? "no such file (a board never saved)" : strerror(e));
        return wsp_board_power_up(&board, e == ENOENT ? WSP_NVM_MISSING : WSP_NVM_BAD_FORMAT,
                                  NULL, 0);
    }
    size_t n = fread(record, 1, sizeof record, f);
    fclose(f);
    snprintf(nvm_detail, sizeof nvm_detail, "%s: %zu bytes", nvm_path, n);
    return wsp_board_power_up(&board, WSP_BOARD_NVM_RECORD, record, n);
}

/* The rename reaches the disk with the folder's entry: fsync the folder too (a
 * failure here leaves the record saved, only not yet durable: not reported). */
static void sync_folder_of(const char *path)
{
    char folder[4200];
    snprintf(folder, sizeof folder, "%s", path);
    char *slash = strrchr(folder, '/');
    if (slash == NULL) {
        snprintf(folder, sizeof folder, ".");
    } else if (slash == folder) {
        folder[1] = '\0'; /* a file in the root folder */
    } else {
        *slash = '\0';
    }
    int fd = open(folder, O_RDONLY | O_DIRECTORY);
    if (fd >= 0) {
        (void)fsync(fd);
        close(fd);
    }
}

static void nvm_save(void)
{
    if (nvm_path == NULL) {
        return;
    }
    uint8_t record[WSP_NVM_RECORD_BYTES];
    size_t n = wsp_board_nvm_record(&board, record, sizeof record);
    char tmp[4200];
    snprintf(tmp, sizeof tmp, "%s.%ld.tmp", nvm_path, (long)getpid());
    int fd = open(tmp, O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (fd < 0 || write(fd, record, n) != (ssize_t)n || fsync(fd) != 0) {
        snprintf(nvm_error, sizeof nvm_error, "NVM %s not saved: %s", nvm_path, strerror(errno));
        if (fd >= 0) {
            close(fd);
        }
        unlink(tmp);
        return;
    }
    close(fd);
    if (rename(tmp, nvm_path) != 0) {
        snprintf(nvm_error, sizeof nvm_error, "NVM %s not saved: %s", nvm_path, strerror(errno));
        unlink(tmp);
        return;
    }
    nvm_saves++;
    nvm_error[0] = '\0'; /* a later save that succeeds clears an earlier failure */
    sync_folder_of(nvm_path);
}

/* ---------------------------------------------------------------- the HAL */

int wsp_hal_send(const wsp_frame_t *f)
{
    struct can_frame cf;
    memset(&cf, 0, sizeof cf);
    cf.can_id = f->id & CAN_SFF_MASK;
    cf.can_dlc = f->dlc;
    memcpy(cf.data, f->data, f->dlc);
    for (int attempt = 0; attempt < 2; attempt++) {
        ssize_t n = write(can_fd, &cf, sizeof cf);
        if (n == (ssize_t)sizeof cf) {
            return 0;
        }
        int e = n < 0 ? errno : EIO;
        if (e == ENODEV || e == ENXIO || e == ENETDOWN) {
            snprintf(last_error, sizeof last_error, "the bus went away (%s)", strerror(e));
            return WSP_HAL_SEND_GONE;
        }
        if ((e == EAGAIN || e == ENOBUFS) && attempt == 0) {
            struct pollfd p = {can_fd, POLLOUT, 0};
            (void)poll(&p, 1, SEND_WAIT_MS); /* then one more try */
            continue;
        }
        snprintf(last_error, sizeof last_error, "Failed to transmit: %s", strerror(e));
        return WSP_HAL_SEND_FAILED;
    }
    snprintf(last_error, sizeof last_error, "Failed to transmit: transmit buffer full");
    return WSP_HAL_SEND_FAILED;
}

void wsp_hal_set_valves(uint8_t bits)
{
    valves_now = bits; /* on the bench the plant's drivers read ValveCommand */
}

void wsp_hal_valve_pulses(const uint8_t pulse_ms[WSP_N_BOGIES])
{
    /* on the bench the plant's valve driver ends them (ValveCommand's PulseN) */
    memcpy(pulses_now, pulse_ms, sizeof pulses_now);
}

uint64_t wsp_hal_monotonic_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
}

/* ---------------------------------------------------------------- the bus */

static int open_can(const char *channel, char *err, size_t errlen)
{
    int fd = socket(PF_CAN, SOCK_RAW, CAN_RAW);
    if (fd < 0) {
        snprintf(err, errlen, "cannot open a SocketCAN socket (%s)", strerror(errno));
        return -1;
    }
    struct ifreq ifr;
    memset(&ifr, 0, sizeof ifr);
    if (strlen(channel) >= sizeof ifr.ifr_name) {
        snprintf(err, errlen, "--channel %s: name too long", channel);
        close(fd);
        return -1;
    }
    strcpy(ifr.ifr_name, channel);
    if (ioctl(fd, SIOCGIFINDEX, &ifr) < 0) {
        snprintf(err, errlen, "no SocketCAN interface %s (%s); create it (make vcan) or "
                 "name another with --channel", channel, strerror(errno));
        close(fd);
        return -1;
    }
    /* Acceptance filters: Sync and the encoders, 11-bit only (as board_filters()). */
    unsigned n = 0;
    const uint32_t *ids = wsp_board_rx_ids(&n);
    struct can_filter filters[WSP_N_BOARD_RX_IDS];
    for (unsigned i = 0; i < n; i++) {
        filters[i].can_id = ids[i];
        filters[i].can_mask = CAN_SFF_MASK | CAN_EFF_FLAG;
    }
    can_err_mask_t err_mask = CAN_ERR_MASK; /* error frames too, as python-can asks */
    int size = RCVBUF_BYTES;
    if (setsockopt(fd, SOL_CAN_RAW, CAN_RAW_FILTER, filters, (socklen_t)(n * sizeof filters[0])) < 0 ||
        setsockopt(fd, SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &err_mask, sizeof err_mask) < 0) {
        snprintf(err, errlen, "cannot set the CAN filters (%s)", strerror(errno));
        close(fd);
        return -1;
    }
    int on = 1; /* kernel receive time stamps: the realtime loop orders frames by them */
    (void)setsockopt(fd, SOL_SOCKET, SO_TIMESTAMPNS, &on, sizeof on);
    if (setsockopt(fd, SOL_SOCKET, SO_RCVBUFFORCE, &size, sizeof size) < 0) {
        (void)setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &size, sizeof size);
    }
    struct sockaddr_can addr;
    memset(&addr, 0, sizeof addr);
    addr.can_family = AF_CAN;
    addr.can_ifindex = ifr.ifr_ifindex;
    if (bind(fd, (struct sockaddr *)&addr, sizeof addr) < 0) {
        snprintf(err, errlen, "cannot bind to %s (%s)", channel, strerror(errno));
        close(fd);
        return -1;
    }
    return fd;
}

/* One queued frame into f, with the kernel's receive time (CLOCK_REALTIME, ns) in
 * *rx_ns when asked: 1, none queued: 0, the bus failed: -1 (stop). */
static int recv_nowait(wsp_frame_t *f, int64_t *rx_ns)
{
    struct can_frame cf;
    char control[CMSG_SPACE(sizeof(struct timespec))];
    struct iovec iov = {&cf, sizeof cf};
    struct msghdr msg;
    memset(&msg, 0, sizeof msg);
    msg.msg_iov = &iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control;
    msg.msg_controllen = sizeof control;
    ssize_t n = recvmsg(can_fd, &msg, MSG_DONTWAIT);
    if (n < 0) {
        if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) {
            return 0;
        }
        snprintf(last_error, sizeof last_error, "bus receive failed: %s", strerror(errno));
        receive_failed = 1;
        return -1;
    }
    if (n != (ssize_t)sizeof cf) {
        return 0; /* not a classic frame (FD frames are not enabled on this socket) */
    }
    if (rx_ns != NULL) {
        *rx_ns = INT64_MIN; /* no time stamp: take the frame */
        for (struct cmsghdr *c = CMSG_FIRSTHDR(&msg); c != NULL; c = CMSG_NXTHDR(&msg, c)) {
            if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SCM_TIMESTAMPNS) {
                struct timespec t;
                memcpy(&t, CMSG_DATA(c), sizeof t);
                *rx_ns = (int64_t)t.tv_sec * 1000000000 + t.tv_nsec;
            }
        }
    }
    memset(f, 0, sizeof *f);
    int wide = (cf.can_id & (CAN_EFF_FLAG | CAN_ERR_FLAG)) != 0;
    f->id = cf.can_id & (wide ? CAN_EFF_MASK : CAN_SFF_MASK);
    f->flags = (uint8_t)(((cf.can_id & CAN_EFF_FLAG) ? WSP_FRAME_EXTENDED : 0u) |
                         ((cf.can_id & CAN_RTR_FLAG) ? WSP_FRAME_REMOTE : 0u) |
                         ((cf.can_id & CAN_ERR_FLAG) ? WSP_FRAME_ERROR : 0u));
    f->dlc = cf.can_dlc > WSP_FRAME_MAX_DLC ? (uint8_t)WSP_FRAME_MAX_DLC : cf.can_dlc;
    memcpy(f->data, cf.data, f->dlc);
    return 1;
}

static int should_stop(void)
{
    return stop_signal || board.bus_gone || receive_failed;
}

/* ---------------------------------------------------------------- the loops */

static void after_tick(uint16_t t, uint32_t previous_faults)
{
    if (board.nvm_save_due) { /* the vehicle stopped: what it learned is kept */
        board.nvm_save_due = 0;
        nvm_save();
    }
    if (wsp_board_faults_changed(&board, previous_faults) && fault_log_n < WSP_FAULT_LOG_MAX) {
        fault_log_tick[fault_log_n] = t;
        fault_log_bits[fault_log_n] = board.out.faults;
        fault_log_n++;
    }
}

static void run_lockstep(void)
{
    struct pollfd p = {can_fd, POLLIN, 0};
    while (!should_stop()) {
        int r = poll(&p, 1, LOCKSTEP_POLL_MS);
        if (r < 0 && errno != EINTR) {
            snprintf(last_error, sizeof last_error, "bus receive failed: %s", strerror(errno));
            receive_failed = 1;
            return;
        }
        wsp_frame_t f;
        while (!should_stop()) {
            int got = recv_nowait(&f, NULL);
            if (got <= 0) {
                break;
            }
            uint16_t tick = 0;
            if (wsp_board_on_frame(&board, &f, &tick) == WSP_BOARD_RX_SYNC) {
                uint32_t before = board.out.faults;
                wsp_board_tick_at(&board, tick);
                after_tick(tick, before);
            }
        }
    }
}

static int64_t realtime_minus_monotonic_ns(void)
{
    struct timespec r, m;
    clock_gettime(CLOCK_REALTIME, &r);
    clock_gettime(CLOCK_MONOTONIC, &m);
    return ((int64_t)r.tv_sec - (int64_t)m.tv_sec) * 1000000000 + (r.tv_nsec - m.tv_nsec);
}

/* Sleep to each deadline; then the frames the kernel received up to the deadline go
 * into the buffers (by their receive time stamps: a late wake-up does not let the
 * tick see readings newer than its deadline, as a board's receive interrupt and
 * on-time timer would not), then the tick. A frame received after the deadline waits
 * for the next tick. */
static void run_realtime(void)
{
    wsp_frame_t held;
    int64_t held_ns = 0;
    int holding = 0;
    wsp_board_rt_start(&board);
    while (!should_stop()) {
        uint64_t deadline = wsp_board_rt_deadline_us(&board);
        struct timespec ts = {(time_t)(deadline / 1000000u), (long)(deadline % 1000000u) * 1000L};
        int rc = clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL);
        if (rc == EINTR) {
            continue; /* a signal: should_stop() says whether to end */
        }
        int64_t deadline_rt_ns = (int64_t)deadline * 1000 + realtime_minus_monotonic_ns();
        uint16_t unused;
        if (holding && held_ns <= deadline_rt_ns) {
            (void)wsp_board_on_frame(&board, &held, &unused);
            holding = 0;
        }
        while (!holding) {
            wsp_frame_t f;
            int64_t rx_ns = 0;
            int got = recv_nowait(&f, &rx_ns);
            if (got < 0) {
                return;
            }
            if (got == 0) {
                break;
            }
            if (rx_ns > deadline_rt_ns) {
                held = f;
                held_ns = rx_ns;
                holding = 1;
            } else {
                (void)wsp_board_on_frame(&board, &f, &unused);
            }
        }
        uint32_t before = board.out.faults;
        uint32_t late = 0;
        if (wsp_board_rt_poll(&board, &late)) {
            after_tick(board.out.tick, before);
            if (jitter_n < JITTER_MAX) {
                jitter_us[jitter_n++] = late;
            }
        }
    }
}

/* ---------------------------------------------------------------- arguments, stats */

typedef struct {
    const char *mode;
    const char *controller;
    const char *channel;
    const char *stats;
    const char *nvm;
    int rt_priority;
} options_t;

static int usage_error(const char *what)
{
    fprintf(stderr, "firmware: error: %s\n", what);
    return 2;
}

static int parse_args(int argc, char **argv, options_t *o)
{
    char msg[300];
    o->mode = "lockstep";
    o->controller = WSP_BUILD_LOGIC;
    o->channel = "vcan0";
    o->stats = NULL;
    o->nvm = NULL;
    o->rt_priority = 0;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (strcmp(a, "--help") == 0 || strcmp(a, "-h") == 0) {
            printf("usage: %s [--mode lockstep|realtime] [--controller paper|adaptive|off] "
                   "[--interface socketcan] [--channel CH] [--stats FILE] [--nvm FILE] "
                   "[--pulses-per-rev N] [--rt-priority 1-99]\n"
                   "The C WSP firmware on SocketCAN, built for %s (logic %s, "
                   "pulses_per_rev %d).\n",
                   argv[0], WSP_CALIBRATION_SOURCE, WSP_BUILD_LOGIC, WSP_BUILD_PULSES_PER_REV);
            exit(0);
        }
        if (v == NULL) {
            snprintf(msg, sizeof msg, "argument %s: expected a value (see --help)", a);
            return usage_error(msg);
        }
        i++;
        if (strcmp(a, "--mode") == 0) {
            if (strcmp(v, "lockstep") != 0 && strcmp(v, "realtime") != 0) {
                snprintf(msg, sizeof msg, "argument --mode: invalid choice '%s' (choose from "
                         "'lockstep', 'realtime')", v);
                return usage_error(msg);
            }
            o->mode = v;
        } else if (strcmp(a, "--controller") == 0) {
            if (strcmp(v, "paper") != 0 && strcmp(v, "adaptive") != 0 && strcmp(v, "off") != 0) {
                snprintf(msg, sizeof msg, "argument --controller: invalid choice '%s' (choose "
                         "from 'paper', 'adaptive', 'off')", v);
                return usage_error(msg);
            }
            if (strcmp(v, "off") != 0 && strcmp(v, WSP_BUILD_LOGIC) != 0) {
                snprintf(msg, sizeof msg, "argument --controller: this executable is built "
                         "for the %s logic (%s), not %s; build one for it "
                         "(python -m firmware.board_c DIR --controller %s)",
                         WSP_BUILD_LOGIC, WSP_CALIBRATION_SOURCE, v, v);
                return usage_error(msg);
            }
            o->controller = v;
        } else if (strcmp(a, "--interface") == 0) {
            if (strcmp(v, "socketcan") != 0) {
                snprintf(msg, sizeof msg, "argument --interface: the C firmware speaks "
                         "SocketCAN only, not '%s'; use --interface socketcan", v);
                return usage_error(msg);
            }
        } else if (strcmp(a, "--channel") == 0) {
            o->channel = v;
        } else if (strcmp(a, "--stats") == 0) {
            o->stats = v;
        } else if (strcmp(a, "--nvm") == 0) {
            o->nvm = v;
        } else if (strcmp(a, "--pulses-per-rev") == 0) {
            char *end = NULL;
            long n = strtol(v, &end, 10);
            if (end == v || *end != '\0' || n != WSP_BUILD_PULSES_PER_REV) {
                snprintf(msg, sizeof msg, "argument --pulses-per-rev: this executable is built "
                         "for %d pulses per revolution, not '%s'; build one for it "
                         "(python -m firmware.board_c)", WSP_BUILD_PULSES_PER_REV, v);
                return usage_error(msg);
            }
        } else if (strcmp(a, "--calibration") == 0) {
            snprintf(msg, sizeof msg, "argument --calibration: this executable is built for "
                     "%s; build one for %s (python -m firmware.board_c)",
                     WSP_CALIBRATION_SOURCE, v);
            return usage_error(msg);
        } else if (strcmp(a, "--rt-priority") == 0) {
            char *end = NULL;
            long n = strtol(v, &end, 10);
            if (end == v || *end != '\0' || n < 1 || n > 99) {
                snprintf(msg, sizeof msg, "argument --rt-priority: must be an integer from 1 "
                         "to 99, not '%s'", v);
                return usage_error(msg);
            }
            o->rt_priority = (int)n;
        } else {
            snprintf(msg, sizeof msg, "unrecognized argument %s (see --help)", a);
            return usage_error(msg);
        }
    }
    return 0;
}

static void json_string(FILE *f, const char *s)
{
    fputc('"', f);
    for (; *s; s++) {
        unsigned char c = (unsigned char)*s;
        if (c == '"' || c == '\\') {
            fprintf(f, "\\%c", c);
        } else if (c < 0x20) {
            fprintf(f, "\\u%04x", c);
        } else {
            fputc(c, f);
        }
    }
    fputc('"', f);
}

static int write_stats(const char *path, const options_t *o, const char *scheduling)
{
    static const char *const fault_names[WSP_N_FAULT_BITS] = WSP_FAULT_BIT_NAMES;
    FILE *f = fopen(path, "w");
    if (f == NULL) {
        fprintf(stderr, "firmware: error: --stats %s: cannot be written (%s)\n", path,
                strerror(errno));
        return -1;
    }
    struct rusage ru;
    getrusage(RUSAGE_SELF, &ru);
    double cpu = (double)(ru.ru_utime.tv_sec + ru.ru_stime.tv_sec) +
                 (double)(ru.ru_utime.tv_usec + ru.ru_stime.tv_usec) / 1e6;
    fprintf(f, "{\"firmware\": \"c\", \"mode\": \"%s\", \"controller\": \"%s\", ", o->mode,
            o->controller);
    fprintf(f, "\"calibration\": ");
    json_string(f, WSP_CALIBRATION_SOURCE);
    if (scheduling) {
        fprintf(f, ", \"scheduling\": \"%s\"", scheduling);
    }
    if (strcmp(o->mode, "realtime") == 0) {
        fprintf(f, ", \"jitter_us\": [");
        for (unsigned i = 0; i < jitter_n; i++) {
            fprintf(f, "%s%" PRIu32, i ? ", " : "", jitter_us[i]);
        }
        fprintf(f, "], \"overruns\": %" PRIu32, board.overruns);
    }
    fprintf(f, ", \"ticks\": %" PRIu32 ", \"frames_in\": %" PRIu32 ", \"rejected\": {",
            board.ticks, board.frames_in);
    int first = 1;
    for (int k = 0; k < WSP_REJECT_KINDS; k++) {
        if (board.rejected[k]) {
            fprintf(f, "%s\"%s\": %" PRIu32, first ? "" : ", ",
                    wsp_board_reject_name((wsp_board_reject_t)k), board.rejected[k]);
            first = 0;
        }
    }
    fprintf(f, "}, \"send_errors\": %" PRIu32 ", \"last_error\": ", board.send_errors);
    json_string(f, last_error);
    fprintf(f, ", \"fault_counters\": {");
    first = 1;
    for (int bit = 0; bit < WSP_N_FAULT_BITS; bit++) {
        if (board.core.v.fault_count[bit]) {
            fprintf(f, "%s\"%s\": %u", first ? "" : ", ", fault_names[bit],
                    (unsigned)board.core.v.fault_count[bit]);
            first = 0;
        }
    }
    fprintf(f, "}, \"fault_log\": [");
    for (unsigned i = 0; i < fault_log_n; i++) {
        fprintf(f, "%s[%" PRIu32 ", %" PRIu32 "]", i ? ", " : "", fault_log_tick[i],
                fault_log_bits[i]);
    }
    static const char *const nvm_names[WSP_N_NVM_NAMES] = WSP_NVM_NAMES;
    fprintf(f, "], \"nvm\": {\"path\": ");
    if (nvm_path) {
        json_string(f, nvm_path);
    } else {
        fprintf(f, "null");
    }
    fprintf(f, ", \"load\": \"%s\", \"detail\": ",
            board.nvm_code < WSP_N_NVM_NAMES ? nvm_names[board.nvm_code] : "?");
    json_string(f, nvm_detail);
    fprintf(f, ", \"saves\": %u, \"error\": ", nvm_saves);
    json_string(f, nvm_error);
    fprintf(f, "}, \"logic\": \"%s\", \"wheel_factor\": [", WSP_BUILD_LOGIC);
    for (int j = 0; j < WSP_N_WHEELSETS; j++) {
        fprintf(f, "%s%" PRId32, j ? ", " : "", board.core.v.wheel_factor[j]);
    }
    fprintf(f, "], \"cpu_time_s\": %.3f}\n", cpu);
    return fclose(f) == 0 ? 0 : -1;
}

static void on_signal(int signum)
{
    (void)signum;
    stop_signal = 1;
}

static const char *set_realtime_priority(int priority)
{
    static char policy[16];
    struct sched_param sp;
    memset(&sp, 0, sizeof sp);
    sp.sched_priority = priority;
    if (sched_setscheduler(0, SCHED_FIFO, &sp) != 0) {
        fprintf(stderr, "firmware: warning: cannot run as SCHED_FIFO %d ([Errno %d] %s); give "
                "the process CAP_SYS_NICE or an rtprio limit (ulimit -r) for steady timing\n",
                priority, errno, strerror(errno));
        return "other";
    }
    snprintf(policy, sizeof policy, "fifo:%d", priority);
    return policy;
}

int main(int argc, char **argv)
{
    options_t o;
    int rc = parse_args(argc, argv, &o);
    if (rc) {
        return rc;
    }
    static const wsp_core_consts_t cal = WSP_CALIBRATION_CONSTS;
    if (strcmp(o.mode, "lockstep") == 0 && cal.tick_us != (int32_t)WSP_SYNC_PERIOD_US) {
        fprintf(stderr, "firmware: error: %s: field 'timing.tick_period_s': is %" PRId32
                " us, but lockstep ticks on every Sync (%u us, the cycle time of Sync in "
                "wsp.dbc); fix: use %u us in lockstep, or run --mode realtime\n",
                WSP_CALIBRATION_SOURCE, cal.tick_us, WSP_SYNC_PERIOD_US, WSP_SYNC_PERIOD_US);
        return 2;
    }
    char err[300];
    can_fd = open_can(o.channel, err, sizeof err);
    if (can_fd < 0) {
        fprintf(stderr, "firmware: error: %s\n", err);
        return 2;
    }
    wsp_board_init(&board, &cal,
                   strcmp(o.controller, "off") == 0 ? WSP_BOARD_CONTROLLER_OFF
                                                    : WSP_BOARD_CONTROLLER_ON);
    nvm_path = o.nvm;
    static const char *const nvm_names[WSP_N_NVM_NAMES] = WSP_NVM_NAMES;
    uint8_t loaded = nvm_load();
    const char *load_name = loaded < WSP_N_NVM_NAMES ? nvm_names[loaded] : "?";
    if (loaded != WSP_NVM_LOADED) {
        fprintf(stderr, "firmware: NVM %s: %s; factors of 1\n", load_name, nvm_detail);
    } else {
        fprintf(stderr, "firmware: NVM %s: %s\n", load_name, nvm_detail);
    }
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal; /* no SA_RESTART: poll and clock_nanosleep return EINTR */
    sigemptyset(&sa.sa_mask);
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGINT, &sa, NULL);
    const char *scheduling = o.rt_priority ? set_realtime_priority(o.rt_priority) : NULL;
    printf("firmware: ready\n");
    fflush(stdout);
    if (strcmp(o.mode, "lockstep") == 0) {
        run_lockstep();
    } else {
        run_realtime();
    }
    wsp_board_safe_state(&board);
    nvm_save();
    close(can_fd);
    if (o.stats && write_stats(o.stats, &o, scheduling) != 0) {
        return 1;
    }
    if (nvm_error[0] != '\0') {
        fprintf(stderr, "firmware: error: %s\n", nvm_error);
    }
    if (last_error[0] != '\0') {
        fprintf(stderr, "firmware: stopped: %s; valves de-energised\n", last_error);
        return 1;
    }
    printf("firmware: stopped after %" PRIu32 " ticks; valves de-energised\n", board.ticks);
    return nvm_error[0] != '\0' ? 1 : 0;
}
