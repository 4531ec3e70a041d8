/*
 * Golden vector runner: replays every tests/vectors file into the C core, bit-exactly.
 *
 *     wsp_vectors FILE... | @LIST  exit 0: every field of every tick equal; 1: a mismatch
 *                                  (the first per file is printed); 2: a file it cannot use
 *
 * @LIST names a text file with one vector path a line: QEMU's semihosting command line
 * (-append) is limited to a few hundred characters.
 *
 *     wsp_vectors --run-adaptive FILE... | @LIST
 *
 * measures only (bench/bench_port.py): the files' inputs through the adaptive logic
 * (consts.mode forced; its constants are in every calibration), outputs not compared.
 *
 * The format is tests/vectors/README.md: '#' header lines, then one tick a line, each
 * field as a decimal and a 0x-hex token (both are parsed and must agree), a lone '|'
 * between the 25 input and the 27 output fields.  Each file's core is initialised from
 * the calibration table (wsp_vector_cals.h) entry named in its first line, and the same
 * binary runs on the host and, through semihosting, on the Cortex-M4.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "wsp_core.h"
#include "wsp_measure.h"
#include "wsp_vector_cals.h"

#define N_IN 25
#define N_OUT 27
#define N_FIELDS (N_IN + N_OUT)
#define LINE_MAX_CHARS 4096
#define MAGIC "# wsp-core-vectors 1: "

static const char *const OUT_NAMES[N_OUT] = {
    "no0", "no1", "no2", "nc0", "nc1", "nc2", "v_est",
    "wheel_speed0", "wheel_speed1", "wheel_speed2", "wheel_speed3", "wheel_speed4",
    "wheel_speed5", "creep0", "creep1", "creep2", "creep3", "creep4", "creep5",
    "bogie_state0", "bogie_state1", "bogie_state2", "faults", "tick",
    "pulse0", "pulse1", "pulse2",
};

/* 1 for the int32 output fields (v_est, wheel_speed, creep), else unsigned. */
static int is_signed_out(int i)
{
    return i >= 6 && i <= 18;
}

static char line[LINE_MAX_CHARS];
static wsp_core_state_t state;
static wsp_core_consts_t forced;
static int run_adaptive; /* --run-adaptive: force the adaptive logic, compare nothing */

/* Parse the 52 fields of one tick line into vals; 0 on success, else -1. */
static int parse_tick(char *p, int64_t vals[N_FIELDS])
{
    int i;
    for (i = 0; i < N_FIELDS; i++) {
        char *end;
        long long dec;
        unsigned long long hex;
        if (i == N_IN) {
            while (*p == ' ') {
                p++;
            }
            if (*p != '|') {
                return -1;
            }
            p++;
        }
        dec = strtoll(p, &end, 10);
        if (end == p) {
            return -1;
        }
        p = end;
        while (*p == ' ') {
            p++;
        }
        if (p[0] != '0' || p[1] != 'x') {
            return -1;
        }
        hex = strtoull(p, &end, 16);
        if (end == p) {
            return -1;
        }
        p = end;
        if (i >= N_IN && is_signed_out(i - N_IN)) {
            if ((int64_t)(int32_t)(uint32_t)hex != dec) {
                return -1;
            }
        } else if ((unsigned long long)dec != hex || dec < 0) {
            return -1;
        }
        vals[i] = dec;
    }
    while (*p == ' ') {
        p++;
    }
    return (*p == '\n' || *p == '\0') ? 0 : -1;
}

static void fill_inputs(const int64_t *vals, wsp_core_inputs_t *in)
{
    int j;
    for (j = 0; j < WSP_N_WHEELSETS; j++) {
        in->pulse_count[j] = (uint16_t)vals[1 + j];
        in->edge_time_us[j] = (uint32_t)vals[7 + j];
        in->sample_time_us[j] = (uint32_t)vals[13 + j];
        in->valid[j] = (uint8_t)vals[19 + j];
    }
}

static void outputs_of(const wsp_core_outputs_t *out, int64_t got[N_OUT])
{
    int i;
    for (i = 0; i < 3; i++) {
        got[i] = out->no_cmd[i];
        got[3 + i] = out->nc_cmd[i];
        got[19 + i] = out->bogie_state[i];
        got[24 + i] = out->pulse_ms[i];
    }
    got[6] = out->v_est;
    for (i = 0; i < WSP_N_WHEELSETS; i++) {
        got[7 + i] = out->wheel_speed[i];
        got[13 + i] = out->creep[i];
    }
    got[22] = out->faults;
    got[23] = out->tick;
}

static const wsp_core_consts_t *consts_of(const char *name)
{
    size_t i;
    for (i = 0; i < wsp_n_vector_cals; i++) {
        if (strcmp(wsp_vector_cals[i].name, name) == 0) {
            return &wsp_vector_cals[i].consts;
        }
    }
    return NULL;
}

/* Replay one file; 0 bit-exact, 1 mismatch, 2 unusable file. */
static int run_file(const char *path)
{
    FILE *f = fopen(path, "r");
    wsp_core_inputs_t in;
    wsp_core_outputs_t out;
    int64_t vals[N_FIELDS];
    int64_t got[N_OUT];
    const wsp_core_consts_t *consts;
    long lineno = 1;
    uint32_t ticks = 0;
    size_t n;
    int i;

    if (f == NULL) {
        printf("error: %s: cannot be opened\n", path);
        return 2;
    }
    if (fgets(line, sizeof line, f) == NULL || strncmp(line, MAGIC, strlen(MAGIC)) != 0) {
        printf("error: %s:1: not a wsp-core-vectors 1 file\n", path);
        fclose(f);
        return 2;
    }
    n = strcspn(line, "\r\n");
    line[n] = '\0';
    consts = consts_of(line + strlen(MAGIC));
    if (consts == NULL) {
        printf("error: %s: run '%s' is not in the calibration table; rebuild (make port)\n",
               path, line + strlen(MAGIC));
        fclose(f);
        return 2;
    }
    if (run_adaptive) {
        forced = *consts;
        forced.mode = WSP_MODE_ADAPTIVE;
        consts = &forced;
    }
    wsp_core_init(&state, consts);
    memset(&in, 0, sizeof in);
    while (fgets(line, sizeof line, f) != NULL) {
        lineno++;
        if (line[0] == '#') {
            if (ticks != 0u) {
                printf("error: %s:%ld: header line after the ticks\n", path, lineno);
                fclose(f);
                return 2;
            }
            continue;
        }
        if (parse_tick(line, vals) != 0 || vals[0] != (int64_t)ticks) {
            printf("error: %s:%ld: not a tick line of 105 tokens with k = %lu\n", path, lineno,
                   (unsigned long)ticks);
            fclose(f);
            return 2;
        }
        fill_inputs(vals, &in);
        wsp_measured_step(&state, &in, &out);
        outputs_of(&out, got);
        for (i = 0; i < N_OUT && !run_adaptive; i++) {
            if (got[i] != vals[N_IN + i]) {
                printf("MISMATCH %s:%ld %s: expected %lld, got %lld\n", path, lineno,
                       OUT_NAMES[i], (long long)vals[N_IN + i], (long long)got[i]);
                fclose(f);
                return 1;
            }
        }
        ticks++;
    }
    fclose(f);
    if (ticks == 0u) {
        printf("error: %s: no tick lines\n", path);
        return 2;
    }
    printf("%s: %lu ticks %s\n", path, (unsigned long)ticks,
           run_adaptive ? "run through the adaptive logic (not compared)" : "bit-exact");
    return 0;
}

static char list_line[LINE_MAX_CHARS];

/* Run every file named in the list file (one a line); the worst result. */
static int run_list(const char *list, int *n_files)
{
    FILE *f = fopen(list, "r");
    int worst = 0;
    if (f == NULL) {
        printf("error: %s: cannot be opened\n", list);
        return 2;
    }
    while (fgets(list_line, sizeof list_line, f) != NULL) {
        int r;
        list_line[strcspn(list_line, "\r\n")] = '\0';
        if (list_line[0] == '\0') {
            continue;
        }
        r = run_file(list_line);
        (*n_files)++;
        if (r > worst) {
            worst = r;
        }
    }
    fclose(f);
    return worst;
}

int main(int argc, char **argv)
{
    int worst = 0;
    int n_files = 0;
    int i;
    if (argc < 2) {
        printf("usage: wsp_vectors FILE... | @LIST\n");
        return 2;
    }
    for (i = 1; i < argc; i++) {
        int r;
        if (strcmp(argv[i], "--run-adaptive") == 0) {
            run_adaptive = 1;
            continue;
        }
        if (argv[i][0] == '@') {
            r = run_list(argv[i] + 1, &n_files);
        } else {
            r = run_file(argv[i]);
            n_files++;
        }
        if (r > worst) {
            worst = r;
        }
    }
    if (n_files == 0 && worst == 0) {
        printf("error: no vector files given\n");
        worst = 2;
    }
    wsp_measure_report();
    printf("%s: %d file(s)\n", worst != 0 ? "FAIL" : run_adaptive ? "RAN" : "PASS", n_files);
    return worst;
}
