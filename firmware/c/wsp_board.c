/* wsp_board.c - see wsp_board.h. */
#include "wsp_board.h"

#include <string.h>

#include "wsp_board_facts.h"
#include "wsp_board_nvm.h"
#include "wsp_scaling.h"
#include "wsp_wire.h"

#if WSP_WIRE_N_WHEELSETS != WSP_N_WHEELSETS || WSP_WIRE_N_BOGIES != WSP_N_BOGIES
#error "wsp.dbc and wsp_core.h disagree on the number of wheelsets or bogies"
#endif

static const uint32_t encoder_ids[WSP_N_WHEELSETS] = WSP_ENCODER_IDS;
static const uint8_t encoder_data_ids[WSP_N_WHEELSETS] = WSP_ENCODER_DATA_IDS;
static const uint32_t known_ids[WSP_N_KNOWN_IDS] = WSP_KNOWN_IDS;
static const uint32_t rx_ids[WSP_N_BOARD_RX_IDS] = WSP_BOARD_RX_IDS;
static const wsp_scale_t vest_scale = WSP_VEST_SCALE;
static const wsp_scale_t creep_scale = WSP_CREEP_SCALE;
static const wsp_scale_t factor_scale = WSP_FACTOR_SCALE;
static const char *const reject_names[WSP_REJECT_KINDS] = {
    WSP_REJECT_FORMAT_NAME, WSP_REJECT_UNKNOWN_NAME,  WSP_REJECT_LENGTH_NAME,
    WSP_REJECT_CRC_NAME,    WSP_REJECT_REPEATED_NAME, WSP_REJECT_SEQUENCE_NAME,
};

void wsp_board_init(wsp_board_t *b, const wsp_core_consts_t *cal, uint8_t controller)
{
    memset(b, 0, sizeof *b);
    wsp_core_init(&b->core, cal);
    b->controller = controller;
    b->nvm_code = WSP_NVM_NO_NVM;
    b->logic_code = (uint8_t)(cal->mode == WSP_MODE_PAPER ? WSP_LOGIC_PAPER : WSP_LOGIC_ADAPTIVE);
}

/* A Q8.24 factor as the diagnostics carry it, and back (exact). */
static uint16_t factor_raw(int32_t f)
{
    return (uint16_t)wsp_fixed_to_raw(&factor_scale, f);
}

static int32_t factor_on_wire(int32_t f)
{
    return (int32_t)((int64_t)factor_raw(f) * WSP_FACTOR_BACK_NUM + WSP_FACTOR_BACK_BIAS);
}

uint8_t wsp_board_power_up(wsp_board_t *b, uint8_t read_status, const uint8_t *record,
                           size_t length)
{
    uint8_t code = read_status;
    if (read_status == WSP_BOARD_NVM_RECORD) {
        int32_t factors[WSP_N_WHEELSETS];
        code = wsp_nvm_decode(record, length, factors);
        if (code == WSP_NVM_LOADED) {
            for (int j = 0; j < WSP_N_WHEELSETS; j++) {
                factors[j] = factor_on_wire(factors[j]);
            }
            if (wsp_core_load_factors(&b->core, factors, WSP_N_WHEELSETS) != 0) {
                code = WSP_NVM_OUT_OF_BAND;
            }
        }
    }
    b->nvm_code = code;
    wsp_board_send_diagnostics(b, 1);
    return code;
}

size_t wsp_board_nvm_record(const wsp_board_t *b, uint8_t *out, size_t capacity)
{
    if (capacity < WSP_NVM_RECORD_BYTES) {
        return 0;
    }
    return wsp_nvm_encode(b->core.v.wheel_factor, out);
}

static wsp_board_rx_t reject(wsp_board_t *b, wsp_board_reject_t kind)
{
    b->rejected[kind]++;
    return WSP_BOARD_RX_REJECTED;
}

static int encoder_index(uint32_t id)
{
    for (int j = 0; j < WSP_N_WHEELSETS; j++) {
        if (encoder_ids[j] == id) {
            return j;
        }
    }
    return -1;
}

static int is_known(uint32_t id)
{
    for (unsigned i = 0; i < WSP_N_KNOWN_IDS; i++) {
        if (known_ids[i] == id) {
            return 1;
        }
    }
    return 0;
}

wsp_board_rx_t wsp_board_on_frame(wsp_board_t *b, const wsp_frame_t *f, uint16_t *sync_tick)
{
    b->frames_in++;
    int j = encoder_index(f->id);
    if (j < 0 && f->id != WSP_SYNC_ID) {
        if (f->flags & (WSP_FRAME_ERROR | WSP_FRAME_REMOTE | WSP_FRAME_EXTENDED)) {
            return reject(b, WSP_REJECT_FORMAT);
        }
        return is_known(f->id) ? WSP_BOARD_RX_IGNORED : reject(b, WSP_REJECT_UNKNOWN);
    }
    /* The board's own frames: the checks of Codec.decode, in its order. */
    if (f->flags) {
        return reject(b, WSP_REJECT_FORMAT);
    }
    if (j < 0) {
        WSP_SYNC_FIELDS sync;
        if (f->dlc != WSP_SYNC_LENGTH || WSP_SYNC_UNPACK(&sync, f->data, f->dlc) != 0) {
            return reject(b, WSP_REJECT_LENGTH);
        }
        *sync_tick = sync.tick;
        return WSP_BOARD_RX_SYNC;
    }
    WSP_ENCODER_FIELDS enc;
    if (f->dlc != WSP_ENCODER_LENGTH || WSP_ENCODER_UNPACK(&enc, f->data, f->dlc) != 0) {
        return reject(b, WSP_REJECT_LENGTH);
    }
    if (!wsp_e2e_crc_ok(f->data, f->dlc, encoder_data_ids[j])) {
        return reject(b, WSP_REJECT_CRC);
    }
    wsp_e2e_status_t s = wsp_e2e_counter_update(&b->counters[j], enc.alive_counter,
                                                WSP_ENCODER_COUNTER_MAX_DELTA);
    if (!wsp_e2e_status_ok(s)) {
        return reject(b, s == WSP_E2E_REPEATED ? WSP_REJECT_REPEATED : WSP_REJECT_SEQUENCE);
    }
    b->count[j] = enc.pulse_count;
    b->edge_us[j] = enc.edge_time;
    b->sample_us[j] = enc.sample_time;
    b->fresh[j] = 1;
    return WSP_BOARD_RX_ENCODER;
}

static void send(wsp_board_t *b, uint32_t id, const uint8_t *data, int length)
{
    wsp_frame_t f;
    memset(&f, 0, sizeof f);
    f.id = id;
    if (length < 0 || length > (int)WSP_FRAME_MAX_DLC) { /* cannot happen: the DBC's DLCs */
        b->send_errors++;
        return;
    }
    f.dlc = (uint8_t)length;
    memcpy(f.data, data, (size_t)length);
    int rc = wsp_hal_send(&f);
    if (rc != 0) {
        b->send_errors++;
        if (rc == WSP_HAL_SEND_GONE) {
            b->bus_gone = 1;
        }
    }
}

void wsp_board_send_diagnostics(wsp_board_t *b, uint8_t startup)
{
    const wsp_core_vars_t *v = &b->core.v;
    uint8_t learned = v->factors_learned ? 1u : 0u; /* one flag for every wheelset */
    uint8_t data[WSP_FRAME_MAX_DLC];
    WSP_DIAG1_FIELDS d1;
    memset(&d1, 0, sizeof d1);
    d1.startup = (uint8_t)(startup & 1u);
    d1.nvm_load = b->nvm_code;
    d1.logic = b->logic_code;
    d1.learned1 = learned;
    d1.learned2 = learned;
    d1.learned3 = learned;
    d1.learned4 = learned;
    d1.learned5 = learned;
    d1.learned6 = learned;
    d1.wheel_factor1 = factor_raw(v->wheel_factor[0]);
    d1.wheel_factor2 = factor_raw(v->wheel_factor[1]);
    d1.wheel_factor3 = factor_raw(v->wheel_factor[2]);
    send(b, WSP_DIAG1_ID, data, WSP_DIAG1_PACK(data, &d1, sizeof data));
    WSP_DIAG2_FIELDS d2;
    memset(&d2, 0, sizeof d2);
    d2.wheel_factor4 = factor_raw(v->wheel_factor[3]);
    d2.wheel_factor5 = factor_raw(v->wheel_factor[4]);
    d2.wheel_factor6 = factor_raw(v->wheel_factor[5]);
    send(b, WSP_DIAG2_ID, data, WSP_DIAG2_PACK(data, &d2, sizeof data));
}

/* ValveCommand PulseN of a pulse in ms: whole steps of the DBC's factor, saturating
 * (BoardFrames.valve_bits; a calibration gives only pulses it carries exactly). */
static uint8_t pulse_raw(uint8_t ms)
{
    unsigned raw = ms / WSP_PULSE_STEP_MS;
    return (uint8_t)(raw > WSP_PULSE_RAW_MAX ? WSP_PULSE_RAW_MAX : raw);
}

static void send_valves(wsp_board_t *b, uint8_t bits, const uint8_t pulse_ms[WSP_N_BOGIES],
                        uint16_t tick)
{
    WSP_VALVE_FIELDS v;
    uint8_t data[WSP_FRAME_MAX_DLC];
    memset(&v, 0, sizeof v);
    v.alive_counter = b->valve_counter;
    b->valve_counter = (uint8_t)((b->valve_counter + 1u) % WSP_E2E_COUNTER_MODULO);
    /* bit 2k is bogie k's NO solenoid, bit 2k+1 its NC (can_dbc BoardFrames.valve_bits) */
    v.no1 = (uint8_t)(bits & 1u);
    v.nc1 = (uint8_t)((bits >> 1) & 1u);
    v.no2 = (uint8_t)((bits >> 2) & 1u);
    v.nc2 = (uint8_t)((bits >> 3) & 1u);
    v.no3 = (uint8_t)((bits >> 4) & 1u);
    v.nc3 = (uint8_t)((bits >> 5) & 1u);
    v.pulse1 = pulse_raw(pulse_ms[0]);
    v.pulse2 = pulse_raw(pulse_ms[1]);
    v.pulse3 = pulse_raw(pulse_ms[2]);
    v.tick = tick;
    int n = WSP_VALVE_PACK(data, &v, sizeof data);
    if (n > 0) {
        data[WSP_E2E_CRC_BYTE] = wsp_e2e_crc(data, (size_t)n, WSP_VALVE_COMMAND_DATA_ID);
    }
    send(b, WSP_VALVE_COMMAND_ID, data, n);
}

static void set_valves(wsp_board_t *b, uint8_t bits, const uint8_t pulse_ms[WSP_N_BOGIES])
{
    b->valves = bits;
    memcpy(b->pulse_ms, pulse_ms, sizeof b->pulse_ms);
    wsp_hal_set_valves(bits);
    wsp_hal_valve_pulses(b->pulse_ms);
}

static const uint8_t no_pulses[WSP_N_BOGIES]; /* every command the whole tick */

static const wsp_core_outputs_t *tick(wsp_board_t *b, int use_tick, uint16_t tick_no)
{
    for (int j = 0; j < WSP_N_WHEELSETS; j++) {
        b->in.pulse_count[j] = b->count[j];
        b->in.edge_time_us[j] = b->edge_us[j];
        b->in.sample_time_us[j] = b->sample_us[j];
        b->in.valid[j] = b->fresh[j];
        b->fresh[j] = 0;
    }
    b->last_faults = b->out.faults;
    wsp_core_step(&b->core, &b->in, &b->out);
    b->ticks++;
    const wsp_core_outputs_t *o = &b->out;
    uint16_t t = use_tick ? tick_no : o->tick;
    int on = b->controller == WSP_BOARD_CONTROLLER_ON;

    uint8_t bits = 0;
    uint8_t pulses[WSP_N_BOGIES] = {0}; /* the controller off: none */
    if (on) {
        for (int k = 0; k < WSP_N_BOGIES; k++) {
            bits |= (uint8_t)(((o->no_cmd[k] & 1u) << (2 * k)) | ((o->nc_cmd[k] & 1u) << (2 * k + 1)));
            /* the pulse ValveCommand carries, so the HAL drives what the frame says */
            pulses[k] = (uint8_t)(pulse_raw(o->pulse_ms[k]) * WSP_PULSE_STEP_MS);
        }
    }
    set_valves(b, bits, pulses);
    send_valves(b, bits, pulses, t);

    WSP_STATUS_FIELDS st;
    uint8_t data[WSP_FRAME_MAX_DLC];
    memset(&st, 0, sizeof st);
    st.v_est = (uint16_t)wsp_fixed_to_raw(&vest_scale, o->v_est);
    st.mode1 = on ? o->bogie_state[0] : 0u;
    st.mode2 = on ? o->bogie_state[1] : 0u;
    st.mode3 = on ? o->bogie_state[2] : 0u;
    st.faults = (uint16_t)(o->faults & WSP_STATUS_MASK);
    st.tick = t;
    send(b, WSP_STATUS_ID, data, WSP_STATUS_PACK(data, &st, sizeof data));

    WSP_CREEP_FIELDS cr;
    memset(&cr, 0, sizeof cr);
    cr.creep1 = (int16_t)wsp_fixed_to_raw(&creep_scale, o->creep[0]);
    cr.creep2 = (int16_t)wsp_fixed_to_raw(&creep_scale, o->creep[1]);
    cr.creep3 = (int16_t)wsp_fixed_to_raw(&creep_scale, o->creep[2]);
    cr.creep4 = (int16_t)wsp_fixed_to_raw(&creep_scale, o->creep[3]);
    cr.creep5 = (int16_t)wsp_fixed_to_raw(&creep_scale, o->creep[4]);
    cr.creep6 = (int16_t)wsp_fixed_to_raw(&creep_scale, o->creep[5]);
    send(b, WSP_CREEP_ID, data, WSP_CREEP_PACK(data, &cr, sizeof data));
    if (b->ticks % WSP_DIAG_EVERY_TICKS == 0u) {
        wsp_board_send_diagnostics(b, 0);
    }
    if (o->v_est >= b->core.c.cutoff) {
        b->moving = 1;
    } else if (b->moving) { /* below the cut-off: the vehicle comes to a stop */
        b->moving = 0;
        b->nvm_save_due = 1;
    }
    return o;
}

const wsp_core_outputs_t *wsp_board_tick_at(wsp_board_t *b, uint16_t tick_no)
{
    return tick(b, 1, tick_no);
}

const wsp_core_outputs_t *wsp_board_tick(wsp_board_t *b)
{
    return tick(b, 0, 0);
}

int wsp_board_faults_changed(const wsp_board_t *b, uint32_t previous)
{
    return b->out.faults != previous;
}

void wsp_board_safe_state(wsp_board_t *b)
{
    set_valves(b, 0, no_pulses);
    send_valves(b, 0, no_pulses, b->core.v.tick);
}

void wsp_board_rt_start(wsp_board_t *b)
{
    b->t0_us = wsp_hal_monotonic_us() + (uint64_t)b->core.c.tick_us;
    b->rt_k = 0;
    b->overruns = 0;
}

uint64_t wsp_board_rt_deadline_us(const wsp_board_t *b)
{
    return b->t0_us + (uint64_t)b->rt_k * (uint64_t)b->core.c.tick_us;
}

int wsp_board_rt_poll(wsp_board_t *b, uint32_t *jitter_us)
{
    uint64_t deadline = wsp_board_rt_deadline_us(b);
    uint64_t now = wsp_hal_monotonic_us();
    if (now < deadline) {
        return 0;
    }
    uint64_t late = now - deadline;
    *jitter_us = late > UINT32_MAX ? UINT32_MAX : (uint32_t)late;
    wsp_board_tick(b);
    b->rt_k++;
    uint64_t after = wsp_hal_monotonic_us();
    uint64_t next = wsp_board_rt_deadline_us(b);
    if (after > next) { /* the next deadline already passed: an overrun; skip ahead */
        uint64_t period = (uint64_t)b->core.c.tick_us;
        uint32_t skipped = (uint32_t)((after - next) / period) + 1u;
        b->overruns += skipped;
        b->rt_k += skipped;
    }
    return 1;
}

const uint32_t *wsp_board_rx_ids(unsigned *n)
{
    *n = WSP_N_BOARD_RX_IDS;
    return rx_ids;
}

const char *wsp_board_reject_name(wsp_board_reject_t kind)
{
    return (unsigned)kind < WSP_REJECT_KINDS ? reject_names[kind] : "unknown";
}
