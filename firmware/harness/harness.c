/* smatui_harness: the smatui firmware in simavr, closed through a model of the rig.
 *
 * Loads the firmware ELF into an emulated ATmega2560 at 16 MHz and
 *  - bridges UART0 to a pseudo-terminal (printed as "PTY <path>" on stdout) that the serial backend opens;
 *  - answers as one MCP9600 or MCP9601 per wire at I2C 0x60+i (registers 0x00, 0x02, 0x04, 0x05, 0x06, 0x20);
 *  - emulates the HX711 on D22 (DOUT) / D23 (SCK), 80 or 10 samples/s, with its settling time;
 *  - reads each heater's duty from the timer registers (OCRnx, TOP in OCRnA, COMnx, PORT, DDR) as the firmware set them;
 *  - integrates the paper's linear thermal model per wire, dT/dt = alpha1 (T - T_amb) + alpha2 u, and a
 *    blocked-force model (preload + f_max x smoothstep from 100 to 130 degC of the hottest wire), paced to the
 *    wall clock (1.00x by default).
 * A trace file gets duty changes, injected faults, host frames and the firmware's fault bits, with emulated times.
 * It can lie like the hardware (faults, see firmware/README.md): a detached thermocouple, MCP9600 vs MCP9601 ids and
 * status bits, a chip reset to its defaults, SDA held low by a stuck slave, an HX711 whose DOUT is stuck low or whose
 * count is stuck, a board reset (with --dtr-reset: on every open of the pty, with the bootloader's window), serial
 * overrun, a heater MOSFET stuck on, a weak heater supply. The heater supply runs through a series switch on the
 * firmware's master-enable pin (D9, PH6): while that pin is low no wire heats, not even one whose MOSFET is stuck.
 * Commands on stdin, one per line (each answered "OK ..." or "ERR ..."; "stats" answers "STATS {json}"):
 *   open W 0|1   short W 0|1   missing W 0|1   hold W <degC>|off   temp W <degC>   detach W 0|1
 *   chip W 9600|9601   chip_reset W 1   sda_stuck 0 0|1   hx_stuck_low 0 0|1   hx_stuck_value 0 0|1
 *   hx_rate 0 10|80   board_reset 0 1   overrun 0 <ms>   mosfet_stuck W 0|1   supply_scale 0 <0..1>   stats   quit
 *   tc_swap W <other> (thermocouples W and <other> read each other's wire; tc_swap W W undoes it)
 * EOF on stdin also quits, so the harness never outlives the program that started it.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <pty.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <avr_extint.h>
#include <avr_ioport.h>
#include <avr_twi.h>
#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_irq.h>

#include "sma_proto.h"

#define NW 4
#define F_CPU 16000000u
#define SLICE_CYCLES 4000u /* 0.25 ms: I/O, model and pacing granularity */
#define WINDOW_S 0.1       /* statistics window: one telemetry period at the default setting */

/* ATmega2560 data-space addresses. */
#define A_PORTB 0x25
#define A_DDRE 0x2D
#define A_PORTE 0x2E
#define A_TCCR3A 0x90
#define A_OCR3A 0x98
#define A_OCR3B 0x9A
#define A_OCR3C 0x9C
#define A_TCCR4A 0xA0
#define A_OCR4A 0xA8
#define A_OCR4B 0xAA
#define A_OCR4C 0xAC
#define A_DDRH 0x101
#define A_PORTH 0x102
#define MASTER_EN_BIT (1 << 6) /* PH6 = D9: the series switch in the heater supply */
#define A_MCUSR 0x54
#define MCUSR_EXTRF 0x02

typedef struct {
    uint16_t tccra, ocr, top, port, ddr;
    uint8_t com, bit;
} pwm_map;

/* Wire i: D2 OC3B, D3 OC3C, D7 OC4B, D8 OC4C (as in the sketch); fast PWM mode 15, TOP in OCRnA. */
static const pwm_map PWM[NW] = {
    {A_TCCR3A, A_OCR3B, A_OCR3A, A_PORTE, A_DDRE, 1 << 5, 1 << 4},
    {A_TCCR3A, A_OCR3C, A_OCR3A, A_PORTE, A_DDRE, 1 << 3, 1 << 5},
    {A_TCCR4A, A_OCR4B, A_OCR4A, A_PORTH, A_DDRH, 1 << 5, 1 << 4},
    {A_TCCR4A, A_OCR4C, A_OCR4A, A_PORTH, A_DDRH, 1 << 3, 1 << 5},
};

static struct {
    /* options */
    const char *elf, *trace_path;
    double speed;
    int sensors;
    int hx_present;
    double t_amb, alpha1, alpha2;
    double f_pre, f_max, t_force_lo, t_force_hi;
    double hx_offset, hx_counts_per_n, hx_noise, tc_noise;
    unsigned seed;
    int hx_rate_hz;
    int dtr_reset;
    double boot_window_s;
} opt = {NULL, NULL, 1.0, NW, 1, 35.16, -0.079, 29.22, 0.2, 3.0, 100.0, 130.0, 84000.0, 20000.0, 30.0, 0.05, 1, 80, 0, 1.0};

static avr_t *avr;
static FILE *trace;
static volatile sig_atomic_t stop_requested;
static int quit;

/* ---- model state ---- */
static double temp_c[NW];
static double duty[NW];
static int mosfet_stuck[NW];     /* the wire's MOSFET conducts whatever its gate says */
static int tc_swap[NW] = {0, 1, 2, 3}; /* the wire whose temperature each thermocouple really sits on */
static double supply_scale = 1.0; /* heater supply strength (1 = nominal): a weak supply heats less */
static int supply_on = -1;       /* the master-enable pin as last seen (-1 before the first step) */
static double force_n;

/* ---- MCP9600 ---- */
typedef struct {
    uint8_t present, missing, open, shorted, held, detached;
    uint8_t id_hi; /* 0x40 MCP9600, 0x41 MCP9601 */
    double hold_c;
    unsigned long conversions, lost_conversions, resets;
    int unread; /* the latest conversion has not been read from the hot-junction register yet */
    uint8_t ptr, widx, ridx, selected, reading;
    uint8_t sensor_cfg, device_cfg, status_upd;
    int16_t th_reg;
    double next_conv_s;
} mcp_t;
static mcp_t mcp[NW];
static avr_irq_t *twi_in;
static int sda_stuck, sda_clocks;
static unsigned long sda_releases;

/* ---- HX711 ---- */
static avr_irq_t *hx_dout;
static int hx_ready, hx_bit;
static uint32_t hx_word;
static int32_t hx_raw;
static double hx_next_s, hx_settle_until_s;
static int hx_stuck_low, hx_stuck_value;
static unsigned long hx_conversions;

/* ---- board resets and the bootloader window ---- */
static uint64_t cycle_base;  /* cycles before the last reset: simavr restarts avr->cycle at 0 */
static double boot_until_s = -1; /* > now: the (emulated) bootloader runs instead of the firmware */
static unsigned long board_resets, boot_bytes_swallowed;
static double overrun_until_s = -1;
static unsigned long overrun_dropped, overrun_count;

/* ---- UART / pty ---- */
static int pty_master = -1, pty_slave = -1;
static char pty_name[128];
static avr_irq_t *uart_in;
static int uart_xoff;
static uint8_t host_q[8192];
static size_t host_q_head, host_q_len;
static uint8_t mcu_out[8192];
static size_t mcu_out_len;
static sma_decoder host_dec, mcu_dec;
static unsigned long host_frames, host_bytes, mcu_frames, mcu_bytes, dropped_tx, mcu_telemetry;
static double last_host_frame_s = -1;
static int mcu_status = -1, mcu_ch[NW] = {-1, -1, -1, -1};

/* ---- loop-time statistics ---- */
static uint64_t slept_cycles, busy_start, busy_cycles, busy_pulse_max;
static int busy_high;
static uint64_t win_start_cycle, win_slept0, win_busy0;
static unsigned long windows;
static double busy_sum, busy_max, awake_sum, awake_max;

static unsigned long long run_calls;
static uint64_t now_cycles(void) { return cycle_base + avr->cycle; }
static double emu_s(void) { return (double)now_cycles() / F_CPU; }

static void tracef(const char *fmt, ...) {
    if (!trace)
        return;
    va_list ap;
    fprintf(trace, "%.6f ", emu_s());
    va_start(ap, fmt);
    vfprintf(trace, fmt, ap);
    va_end(ap);
    fputc('\n', trace);
    fflush(trace);
}

static double gauss(void) { /* Box-Muller on rand_r: seeded, so runs repeat */
    static unsigned state;
    static int init;
    if (!init) {
        state = opt.seed;
        init = 1;
    }
    double u1 = (rand_r(&state) + 1.0) / (RAND_MAX + 2.0), u2 = (rand_r(&state) + 1.0) / (RAND_MAX + 2.0);
    return sqrt(-2.0 * log(u1)) * cos(2.0 * M_PI * u2);
}

/* ---- logging: simavr's messages go to stderr, stdout is our protocol ---- */
static void logger(avr_t *a, const int level, const char *fmt, va_list ap) {
    (void)a;
    if (level <= LOG_WARNING)
        vfprintf(stderr, fmt, ap);
}

/* ---- sleep accounting: replaces simavr's default, which would usleep() for the sleep time ---- */
static void on_sleep(avr_t *a, avr_cycle_count_t how_long) {
    (void)a;
    slept_cycles += how_long + 1;
}

/* ---- MCP9600 emulation on the TWI bus ---- */
static double conv_period_s(const mcp_t *m) {
    static const double per[4] = {0.320, 0.080, 0.020, 0.005}; /* 18, 16, 14, 12 bit */
    return per[(m->device_cfg >> 5) & 3];
}

/* MCP9601: bit 4 open circuit, bit 5 short circuit. MCP9600: no such detection; an open input drifts to the rail and
 * sets bit 4 "input range"; a shorted one just reads the cold junction. */
static uint8_t mcp_status(const mcp_t *m) {
    uint8_t st = m->status_upd ? 0x40 : 0;
    if (m->id_hi == 0x41)
        st |= (m->open ? 0x10 : 0) | (m->shorted ? 0x20 : 0);
    else
        st |= m->open ? 0x10 : 0;
    return st;
}

static uint8_t mcp_read(mcp_t *m) {
    uint8_t i = m->ridx++;
    switch (m->ptr) {
    case 0x00:
        if (i == 1)
            m->unread = 0;
        return i == 0 ? (uint8_t)((uint16_t)m->th_reg >> 8) : (uint8_t)m->th_reg;
    case 0x02: { int16_t cj = (int16_t)lround(opt.t_amb * 16); return i == 0 ? (uint8_t)((uint16_t)cj >> 8) : (uint8_t)cj; }
    case 0x04: return mcp_status(m);
    case 0x05: return m->sensor_cfg;
    case 0x06: return m->device_cfg;
    case 0x20: return i == 0 ? m->id_hi : 0x11;
    default: return 0;
    }
}

static void mcp_write(mcp_t *m, uint8_t v) {
    switch (m->ptr) {
    case 0x04: if (!(v & 0x40)) m->status_upd = 0; break; /* the host clears the update flag by writing 0 */
    case 0x05: m->sensor_cfg = v; break;
    case 0x06: m->device_cfg = v; break;
    default: break;
    }
}

static void twi_hook(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq, (void)param;
    avr_twi_msg_irq_t v;
    v.u.v = value;
    if (v.u.twi.msg & TWI_COND_STOP)
        for (int w = 0; w < NW; w++)
            mcp[w].selected = 0;
    if (v.u.twi.msg & TWI_COND_START) {
        uint8_t a7 = v.u.twi.addr >> 1;
        if (sda_stuck) { /* a slave holds SDA low: nobody can be addressed */
            for (int w = 0; w < NW; w++)
                mcp[w].selected = 0;
            return;
        }
        for (int w = 0; w < NW; w++) {
            mcp_t *m = &mcp[w];
            m->selected = 0;
            if (a7 == 0x60 + w && m->present && !m->missing) {
                m->selected = 1;
                m->reading = v.u.twi.addr & 1;
                m->widx = 0;
                m->ridx = 0;
                avr_raise_irq(twi_in, avr_twi_irq_msg(TWI_COND_ACK, v.u.twi.addr, 1));
            }
        }
    }
    for (int w = 0; w < NW; w++) {
        mcp_t *m = &mcp[w];
        if (!m->selected)
            continue;
        if (v.u.twi.msg & TWI_COND_WRITE) {
            avr_raise_irq(twi_in, avr_twi_irq_msg(TWI_COND_ACK, v.u.twi.addr, 1));
            if (m->widx++ == 0)
                m->ptr = v.u.twi.data;
            else
                mcp_write(m, v.u.twi.data);
        }
        if (v.u.twi.msg & TWI_COND_READ)
            avr_raise_irq(twi_in, avr_twi_irq_msg(TWI_COND_READ, v.u.twi.addr, mcp_read(m)));
    }
}

static void mcp_step(double t) {
    for (int w = 0; w < NW; w++) {
        mcp_t *m = &mcp[w];
        if (!m->present || t < m->next_conv_s)
            continue;
        m->next_conv_s = t + conv_period_s(m);
        /* Detached from the wire (or shorted on an MCP9600): the junction sits at room temperature. */
        double reported = m->held ? m->hold_c
                          : (m->detached || (m->shorted && m->id_hi != 0x41)) ? opt.t_amb + 0.25 * gauss()
                                                                             : temp_c[tc_swap[w]] + opt.tc_noise * gauss();
        /* An open input reads as the ADC rail; the firmware must ignore it because of the status bit. */
        m->th_reg = m->open ? 0x7FF0 : (int16_t)lround(reported * 16.0);
        m->conversions++;
        if (m->unread && m->conversions > 1)
            m->lost_conversions++; /* the previous conversion was overwritten before the firmware read it */
        m->unread = 1;
        m->status_upd = 1;
    }
}

/* ---- lines held by a faulty part: an external driver wins over the AVR's pull-up ---- */
static void hold_line(char port, uint8_t mask, int held) {
    avr_ioport_external_t e;
    memset(&e, 0, sizeof e);
    e.name = (unsigned)port;
    e.mask = held ? mask : 0;
    e.value = 0;
    avr_ioctl(avr, AVR_IOCTL_IOPORT_SET_EXTERNAL(port), &e);
}

/* ---- HX711 ---- */
static void hx_set_dout(int level) { avr_raise_irq(hx_dout, (level && !hx_stuck_low) ? 1 : 0); }

static void hx_sck_hook(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq, (void)param;
    if (hx_stuck_low) {
        hx_set_dout(0); /* DOUT held low: the firmware clocks in zeros */
        return;
    }
    if (!value || !hx_ready)
        return; /* only rising edges of a pending conversion shift data */
    if (hx_bit < 24) {
        hx_set_dout((hx_word >> (23 - hx_bit)) & 1);
        hx_bit++;
    } else { /* 25th pulse: conversion consumed, gain 128 for the next one */
        hx_ready = 0;
        hx_bit = 0;
        hx_set_dout(1);
    }
}

/* Power-up or a RATE change: the next conversions are not settled (datasheet: 400 ms at 10 Hz, 50 ms at 80 Hz). */
static void hx_restart(double t) {
    hx_settle_until_s = t + (opt.hx_rate_hz == 10 ? 0.400 : 0.050);
    hx_next_s = t + 1.0 / opt.hx_rate_hz;
}

static void hx_step(double t) {
    if (!opt.hx_present || t < hx_next_s)
        return;
    hx_next_s += 1.0 / opt.hx_rate_hz;
    if (hx_stuck_low || (hx_ready && hx_bit > 0))
        return; /* no conversions at all; or a read is under way: keep its word */
    hx_conversions++;
    if (hx_stuck_value && hx_conversions > 1) {
        hx_ready = 1; /* the same word again */
        hx_bit = 0;
        hx_set_dout(0);
        return;
    }
    double counts = opt.hx_offset + force_n * opt.hx_counts_per_n + opt.hx_noise * gauss();
    if (t < hx_settle_until_s)
        counts += 40000.0 * gauss(); /* not settled: about 2 N off */
    if (counts > 8388607.0) counts = 8388607.0;
    if (counts < -8388608.0) counts = -8388608.0;
    hx_raw = (int32_t)lround(counts);
    hx_word = (uint32_t)hx_raw & 0xFFFFFFu;
    hx_ready = 1;
    hx_bit = 0;
    hx_set_dout(0);
}

/* ---- SDA held low by a slave that lost track mid-byte: it lets go after a few SCL clocks ---- */
#define SDA_RELEASE_CLOCKS 5
static int scl_level = 1;

static void set_sda_stuck(int on) {
    sda_stuck = on;
    sda_clocks = 0;
    hold_line('D', 0x02, on);
    avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 1), on ? 0 : 1);
}

static void scl_hook(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq, (void)param;
    int rising = value && !scl_level;
    scl_level = value ? 1 : 0;
    if (rising && sda_stuck && ++sda_clocks >= SDA_RELEASE_CLOCKS) {
        set_sda_stuck(0);
        sda_releases++;
        tracef("sda released after %d clocks", SDA_RELEASE_CLOCKS);
    }
}

/* ---- board reset: simavr zeroes the I/O registers (and, in newer versions, its cycle counter) ---- */
static void board_reset(int bootloader) {
    uint64_t before = avr->cycle;
    avr_reset(avr);
    if (avr->cycle < before) /* newer simavr restarts the counter at 0, 1.6 keeps counting */
        cycle_base += before - avr->cycle;
    /* The stk500v2 bootloader clears MCUSR before it starts the sketch; without it simavr shows the real cause. */
    avr->data[A_MCUSR] = bootloader ? 0 : MCUSR_EXTRF;
    uart_xoff = 0;
    hx_set_dout(hx_ready ? 0 : 1);
    if (sda_stuck)
        set_sda_stuck(1);
    board_resets++;
    if (bootloader)
        boot_until_s = emu_s() + opt.boot_window_s;
    tracef("board reset%s", bootloader ? " (bootloader window)" : "");
}

/* ---- heaters: the duty the timer registers produce ---- */
static uint16_t rd16(uint16_t a) { return (uint16_t)(avr->data[a] | (avr->data[a + 1] << 8)); }

static double pwm_duty(int w) {
    const pwm_map *p = &PWM[w];
    if (!(avr->data[p->ddr] & p->bit))
        return 0.0; /* not an output: the MOSFET gate pull-down keeps it off */
    if (avr->data[p->tccra] & p->com) {
        double top = rd16(p->top) + 1.0, on = rd16(p->ocr) + 1.0;
        return on >= top ? 1.0 : on / top;
    }
    return (avr->data[p->port] & p->bit) ? 1.0 : 0.0;
}

/* ---- model ---- */
static double smoothstep(double x) {
    if (x <= 0) return 0;
    if (x >= 1) return 1;
    return x * x * (3 - 2 * x);
}

/* The master-enable output: high (and an output) lets the supply through the series switch. */
static int master_enabled(void) {
    return (avr->data[A_DDRH] & MASTER_EN_BIT) && (avr->data[A_PORTH] & MASTER_EN_BIT);
}

static void model_step(double dt) {
    double s = 0;
    int on = master_enabled();
    if (on != supply_on) {
        supply_on = on;
        tracef("supply %s", on ? "on" : "off");
    }
    for (int w = 0; w < NW; w++) {
        double d = pwm_duty(w);
        if (fabs(d - duty[w]) > 1e-9) {
            duty[w] = d;
            tracef("duty %d %.6f", w, d);
        }
        /* The power the wire really gets: a stuck MOSFET conducts fully, the supply switch cuts everything. */
        double u = (mosfet_stuck[w] ? 1.0 : d) * (on ? supply_scale : 0.0);
        /* Exact step of dT/dt = alpha1 (T - T_amb) + alpha2 u: the paper's discrete model at any dt. */
        double t_inf = opt.t_amb - opt.alpha2 * u / opt.alpha1;
        temp_c[w] = t_inf + (temp_c[w] - t_inf) * exp(opt.alpha1 * dt);
        double act = smoothstep((temp_c[w] - opt.t_force_lo) / (opt.t_force_hi - opt.t_force_lo));
        if (act > s)
            s = act;
    }
    /* Blocked force: the limb pushes on the load cell as one, so the most-contracted wire sets the force. */
    force_n = opt.f_pre + opt.f_max * s;
}

/* ---- UART bridge ---- */
static void uart_out_hook(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq, (void)param;
    uint8_t b = (uint8_t)value;
    mcu_bytes++;
    if (mcu_out_len < sizeof mcu_out)
        mcu_out[mcu_out_len++] = b;
    else
        dropped_tx++;
    sma_frame f;
    if (sma_decoder_push(&mcu_dec, b, &f)) {
        do {
            mcu_frames++;
            if (f.type == SMA_T_HELLO)
                tracef("mcu hello reset_flags 0x%02x sensors 0x%02x", f.len > 4 ? f.payload[4] : 0, f.len > 3 ? f.payload[3] : 0);
            if (f.type == SMA_T_TELEMETRY)
                mcu_telemetry++;
            if (f.type == SMA_T_TELEMETRY && f.len >= 8) {
                int n = f.payload[5], changed = f.payload[4] != mcu_status;
                for (int w = 0; w < n && w < NW && 8 + 7 * w + 6 < f.len; w++)
                    changed |= f.payload[8 + 7 * w + 6] != mcu_ch[w];
                if (changed) {
                    mcu_status = f.payload[4];
                    char buf[64] = "";
                    for (int w = 0; w < n && w < NW && 8 + 7 * w + 6 < f.len; w++) {
                        mcu_ch[w] = f.payload[8 + 7 * w + 6];
                        snprintf(buf + strlen(buf), sizeof buf - strlen(buf), " 0x%02x", mcu_ch[w]);
                    }
                    tracef("mcu status 0x%02x wires%s", mcu_status, buf);
                }
            }
        } while (sma_decoder_next(&mcu_dec, &f));
    }
}

static void uart_xon_hook(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq, (void)param;
    if (value)
        uart_xoff = 0;
}
static void uart_xoff_hook(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq, (void)param;
    uart_xoff = value ? 1 : 0;
}

static void busy_hook(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq, (void)param;
    if (value && !busy_high) {
        busy_high = 1;
        busy_start = now_cycles();
    } else if (!value && busy_high) {
        busy_high = 0;
        uint64_t d = now_cycles() - busy_start;
        busy_cycles += d;
        if (d > busy_pulse_max)
            busy_pulse_max = d;
    }
}

static void pty_open(void) {
    struct termios tio;
    if (openpty(&pty_master, &pty_slave, pty_name, NULL, NULL) != 0) {
        perror("openpty");
        exit(2);
    }
    /* Raw slave, or the line discipline would echo the firmware's bytes back as host input. */
    tcgetattr(pty_slave, &tio);
    cfmakeraw(&tio);
    cfsetospeed(&tio, B38400); /* the "parked" speed: a client's open sets its own, which is how we see it */
    cfsetispeed(&tio, B38400);
    tcsetattr(pty_slave, TCSANOW, &tio);
    fcntl(pty_master, F_SETFL, fcntl(pty_master, F_GETFL) | O_NONBLOCK);
    /* We keep the slave open ourselves, so a client closing (or being killed) never makes the master fail. */
}

/* A Mega resets when a program opens its port (DTR). A pty has no DTR, but every open sets the line speed: seeing
 * the speed change from the parked value is the open; park it again for the next one. */
static void dtr_poll(void) {
    struct termios tio;
    if (!opt.dtr_reset || tcgetattr(pty_slave, &tio) != 0 || cfgetospeed(&tio) == B38400)
        return;
    cfsetospeed(&tio, B38400);
    cfsetispeed(&tio, B38400);
    tcsetattr(pty_slave, TCSANOW, &tio);
    tracef("host opened the port: DTR reset");
    board_reset(1);
}

static void pty_io(void) {
    if (mcu_out_len) {
        ssize_t k = write(pty_master, mcu_out, mcu_out_len);
        if (k < 0) {
            if (errno == EAGAIN || errno == EIO) {
                dropped_tx += mcu_out_len; /* nobody reading: a real UART would drop them too */
                mcu_out_len = 0;
            }
        } else {
            memmove(mcu_out, mcu_out + k, mcu_out_len - (size_t)k);
            mcu_out_len -= (size_t)k;
        }
    }
    if (host_q_len < sizeof host_q / 2) {
        uint8_t buf[1024];
        ssize_t k = read(pty_master, buf, sizeof buf);
        for (ssize_t i = 0; i < k; i++) {
            host_q[(host_q_head + host_q_len) % sizeof host_q] = buf[i];
            host_q_len++;
        }
    }
    /* The bootloader eats what arrives, and every byte restarts its timeout. */
    if (emu_s() < boot_until_s) {
        if (host_q_len) {
            boot_bytes_swallowed += host_q_len;
            boot_until_s = emu_s() + opt.boot_window_s;
            host_q_head = host_q_len = 0;
        }
        return;
    }
    /* Into the UART's receive FIFO while it has room; it delivers them at the baud rate. */
    while (host_q_len && !uart_xoff) {
        uint8_t b = host_q[host_q_head];
        host_q_head = (host_q_head + 1) % sizeof host_q;
        host_q_len--;
        host_bytes++;
        if (emu_s() < overrun_until_s && overrun_count++ % 4 == 0) {
            overrun_dropped++; /* receive overrun: the byte never reaches the firmware */
            continue;
        }
        avr_raise_irq(uart_in, b);
        sma_frame f;
        if (sma_decoder_push(&host_dec, b, &f)) {
            do {
                host_frames++;
                last_host_frame_s = emu_s();
                tracef("host 0x%02x seq %u", f.type, f.seq);
            } while (sma_decoder_next(&host_dec, &f));
        }
    }
}

/* ---- statistics ---- */
static void window_step(void) {
    uint64_t span = (uint64_t)(WINDOW_S * F_CPU);
    while (now_cycles() - win_start_cycle >= span) {
        double busy = (double)(busy_cycles - win_busy0);
        double awake = (double)span - (double)(slept_cycles - win_slept0);
        if (awake < 0) awake = 0;
        windows++;
        busy_sum += busy;
        awake_sum += awake;
        if (busy > busy_max) busy_max = busy;
        if (awake > awake_max) awake_max = awake;
        win_start_cycle += span;
        win_busy0 = busy_cycles;
        win_slept0 = slept_cycles;
    }
}

static struct timespec wall0;
static double wall_s(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)(t.tv_sec - wall0.tv_sec) + (t.tv_nsec - wall0.tv_nsec) * 1e-9;
}

static void print_stats(void) {
    double w = wall_s();
    printf("STATS {\"t_s\": %.6f, \"wall_s\": %.6f, \"realtime_factor\": %.4f, \"cycle\": %llu, \"duty\": [", emu_s(), w,
           w > 0 ? emu_s() / w : 0.0, (unsigned long long)now_cycles());
    for (int i = 0; i < NW; i++) printf("%s%.6f", i ? ", " : "", duty[i]);
    printf("], \"temp_c\": [");
    for (int i = 0; i < NW; i++) printf("%s%.4f", i ? ", " : "", temp_c[i]);
    printf("], \"force_n\": %.6f, \"hx_raw\": %ld, \"host_frames\": %lu, \"host_bytes\": %lu, \"mcu_frames\": %lu, "
           "\"mcu_bytes\": %lu, \"dropped_tx_bytes\": %lu, \"last_host_frame_t_s\": %.6f, \"mcu_status\": %d, ",
           force_n, (long)hx_raw, host_frames, host_bytes, mcu_frames, mcu_bytes, dropped_tx, last_host_frame_s, mcu_status);
    printf("\"window_s\": %.3f, \"windows\": %lu, \"busy_cycles_mean\": %.1f, \"busy_cycles_max\": %.0f, "
           "\"busy_pulse_max\": %llu, \"awake_cycles_mean\": %.1f, \"awake_cycles_max\": %.0f, \"f_cpu\": %u, \"run_calls\": %llu, \"faults\": {",
           WINDOW_S, windows, windows ? busy_sum / windows : 0.0, busy_max, (unsigned long long)busy_pulse_max,
           windows ? awake_sum / windows : 0.0, awake_max, F_CPU, run_calls);
    const char *names[4] = {"open", "short", "missing", "held"};
    for (int k = 0; k < 4; k++) {
        printf("%s\"%s\": [", k ? ", " : "", names[k]);
        for (int i = 0; i < NW; i++) {
            int v = k == 0 ? mcp[i].open : k == 1 ? mcp[i].shorted : k == 2 ? (mcp[i].missing || !mcp[i].present) : mcp[i].held;
            printf("%s%d", i ? ", " : "", v);
        }
        printf("]");
    }
    printf(", \"detached\": [");
    for (int i = 0; i < NW; i++) printf("%s%d", i ? ", " : "", mcp[i].detached);
    printf("], \"sda_stuck\": %d, \"hx_stuck_low\": %d, \"hx_stuck_value\": %d, \"overrun\": %d}", sda_stuck, hx_stuck_low,
           hx_stuck_value, emu_s() < overrun_until_s);
    printf(", \"chip\": [");
    for (int i = 0; i < NW; i++) printf("%s\"%s\"", i ? ", " : "", mcp[i].id_hi == 0x41 ? "MCP9601" : "MCP9600");
    printf("], \"device_cfg\": [");
    for (int i = 0; i < NW; i++) printf("%s%d", i ? ", " : "", mcp[i].device_cfg);
    printf("], \"conversions\": [");
    for (int i = 0; i < NW; i++) printf("%s%lu", i ? ", " : "", mcp[i].conversions);
    printf("], \"lost_conversions\": [");
    for (int i = 0; i < NW; i++) printf("%s%lu", i ? ", " : "", mcp[i].lost_conversions);
    printf("], \"mosfet_stuck\": [");
    for (int i = 0; i < NW; i++) printf("%s%d", i ? ", " : "", mosfet_stuck[i]);
    printf("], \"supply_on\": %d, \"supply_scale\": %.4f", master_enabled(), supply_scale);
    printf(", \"sda_releases\": %lu, \"hx_rate_hz\": %d, \"hx_conversions\": %lu, \"board_resets\": %lu, "
           "\"in_bootloader\": %d, \"boot_bytes_swallowed\": %lu, \"overrun_dropped\": %lu, \"mcu_telemetry_frames\": %lu}\n",
           sda_releases, opt.hx_rate_hz, hx_conversions, board_resets, emu_s() < boot_until_s, boot_bytes_swallowed,
           overrun_dropped, mcu_telemetry);
    fflush(stdout);
}

/* ---- commands on stdin ---- */
static int fault_cmd(const char *kind, int w, const char *arg) {
    if (w < 0 || w >= NW)
        return -1;
    mcp_t *m = &mcp[w];
    int on = atoi(arg) != 0;
    if (!strcmp(kind, "sda_stuck")) set_sda_stuck(on);
    else if (!strcmp(kind, "hx_stuck_low")) {
        hx_stuck_low = on;
        hold_line('A', 0x01, on);
        hx_ready = 0;
        hx_bit = 0;
        hx_set_dout(on ? 0 : 1);
    } else if (!strcmp(kind, "hx_stuck_value")) hx_stuck_value = on;
    else if (!strcmp(kind, "hx_rate")) {
        int r = atoi(arg);
        if (r != 10 && r != 80) return -1;
        opt.hx_rate_hz = r;
        hx_restart(emu_s());
    } else if (!strcmp(kind, "board_reset")) board_reset(opt.dtr_reset);
    else if (!strcmp(kind, "overrun")) overrun_until_s = emu_s() + atof(arg) / 1000.0;
    else if (!strcmp(kind, "detach")) m->detached = on;
    else if (!strcmp(kind, "chip")) {
        int c = atoi(arg);
        if (c != 9600 && c != 9601) return -1;
        m->id_hi = c == 9601 ? 0x41 : 0x40;
    } else if (!strcmp(kind, "chip_reset")) {
        /* Brown-out: back to the power-on defaults (type K, 18-bit, 320 ms conversions), flag cleared. */
        m->sensor_cfg = 0;
        m->device_cfg = 0;
        m->status_upd = 0;
        /* The reset discards an unread result with the flag: that conversion is lost to the brown-out, not
         * overwritten because the firmware was late (which is what lost_conversions counts). */
        m->unread = 0;
        m->next_conv_s = emu_s() + 0.320;
        m->resets++;
    } else if (!strcmp(kind, "open")) m->open = atoi(arg) != 0;
    else if (!strcmp(kind, "short")) m->shorted = atoi(arg) != 0;
    else if (!strcmp(kind, "missing")) m->missing = atoi(arg) != 0;
    else if (!strcmp(kind, "hold")) {
        if (!strcmp(arg, "off")) m->held = 0;
        else { m->held = 1; m->hold_c = atof(arg); }
    } else if (!strcmp(kind, "temp")) temp_c[w] = atof(arg);
    else if (!strcmp(kind, "mosfet_stuck")) mosfet_stuck[w] = on;
    else if (!strcmp(kind, "tc_swap")) {
        /* Two thermocouples on each other's wires: W reads wire <other> and <other> reads W (W W undoes it). */
        int o = atoi(arg);
        if (o < 0 || o >= NW) return -1;
        tc_swap[tc_swap[w]] = tc_swap[w]; /* undo the pairs either was in */
        tc_swap[tc_swap[o]] = tc_swap[o];
        tc_swap[w] = o;
        tc_swap[o] = w;
    }
    else if (!strcmp(kind, "supply_scale")) {
        double x = atof(arg);
        if (!(x >= 0.0 && x <= 1.0)) return -1;
        supply_scale = x;
    } else return -1;
    tracef("inject %s %d %s", kind, w, arg);
    return 0;
}

static void command(char *line) {
    char kind[16] = "", arg[32] = "";
    int w = -1;
    line[strcspn(line, "\r\n")] = 0;
    if (!line[0]) return;
    if (!strcmp(line, "stats")) { print_stats(); return; }
    if (!strcmp(line, "quit")) { quit = 1; printf("OK quit\n"); fflush(stdout); return; }
    if (sscanf(line, "%15s %d %31s", kind, &w, arg) == 3 && fault_cmd(kind, w, arg) == 0) {
        printf("OK %s\n", line);
    } else {
        printf("ERR unknown command: %s\n", line);
    }
    fflush(stdout);
}

static void stdin_poll(void) {
    static char buf[512];
    static size_t n;
    struct pollfd p = {0, POLLIN, 0};
    while (poll(&p, 1, 0) > 0) {
        if (p.revents & (POLLIN | POLLHUP)) {
            ssize_t k = read(0, buf + n, sizeof buf - 1 - n);
            if (k <= 0) { quit = 1; return; } /* the program that started us is gone */
            n += (size_t)k;
            buf[n] = 0;
            char *nl;
            while ((nl = memchr(buf, '\n', n))) {
                *nl = 0;
                command(buf);
                size_t used = (size_t)(nl - buf) + 1;
                memmove(buf, buf + used, n - used);
                n -= used;
            }
            if (n >= sizeof buf - 1) n = 0;
        } else {
            return;
        }
    }
}

static void on_signal(int sig) { (void)sig; stop_requested = 1; }

static void usage(void) {
    fprintf(stderr,
            "usage: smatui_harness --elf FILE [--trace FILE] [--speed X (1 = real time, 0 = unpaced)] [--sensors N]\n"
            "       [--no-hx711] [--fault open:W|short:W|missing:W]... [--t-amb C] [--alpha1 X] [--alpha2 X] [--seed N]\n"
            "       [--hx-offset COUNTS] [--hx-counts-per-n X] [--f-max N] [--f-pre N] [--hx-rate 10|80]\n"
            "       [--mcp9601 MASK (wires with an MCP9601)] [--dtr-reset (reset on each open)] [--boot-ms MS]\n");
    exit(2);
}

int main(int argc, char **argv) {
    const char *faults[16];
    int nfaults = 0, mcp9601_mask = 0;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--no-hx711")) { opt.hx_present = 0; continue; }
        if (!strcmp(a, "--dtr-reset")) { opt.dtr_reset = 1; continue; }
        if (!v) usage();
        i++;
        if (!strcmp(a, "--elf")) opt.elf = v;
        else if (!strcmp(a, "--trace")) opt.trace_path = v;
        else if (!strcmp(a, "--speed")) opt.speed = atof(v);
        else if (!strcmp(a, "--sensors")) opt.sensors = atoi(v);
        else if (!strcmp(a, "--fault") && nfaults < 16) faults[nfaults++] = v;
        else if (!strcmp(a, "--t-amb")) opt.t_amb = atof(v);
        else if (!strcmp(a, "--alpha1")) opt.alpha1 = atof(v);
        else if (!strcmp(a, "--alpha2")) opt.alpha2 = atof(v);
        else if (!strcmp(a, "--seed")) opt.seed = (unsigned)atoi(v);
        else if (!strcmp(a, "--hx-offset")) opt.hx_offset = atof(v);
        else if (!strcmp(a, "--hx-counts-per-n")) opt.hx_counts_per_n = atof(v);
        else if (!strcmp(a, "--f-max")) opt.f_max = atof(v);
        else if (!strcmp(a, "--f-pre")) opt.f_pre = atof(v);
        else if (!strcmp(a, "--hx-rate")) opt.hx_rate_hz = atoi(v);
        else if (!strcmp(a, "--mcp9601")) mcp9601_mask = atoi(v);
        else if (!strcmp(a, "--boot-ms")) opt.boot_window_s = atof(v) / 1000.0;
        else usage();
    }
    if (!opt.elf) usage();
    if (opt.hx_rate_hz != 10 && opt.hx_rate_hz != 80) { fprintf(stderr, "--hx-rate must be 10 or 80\n"); return 2; }
    if (opt.alpha1 >= 0) { fprintf(stderr, "alpha1 must be negative (a wire cools towards ambient)\n"); return 2; }

    avr_global_logger_set(logger);
    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(opt.elf, &fw) != 0) {
        fprintf(stderr, "cannot read firmware %s: run make -C firmware\n", opt.elf);
        return 2;
    }
    avr = avr_make_mcu_by_name("atmega2560");
    if (!avr) { fprintf(stderr, "simavr has no atmega2560\n"); return 2; }
    avr_init(avr);
    avr_load_firmware(avr, &fw);
    avr->frequency = F_CPU;
    avr->log = LOG_WARNING;
    avr->sleep = on_sleep;
    /* simavr polls a low INTn pin every cycle in "strict" level-trigger mode even when the interrupt is off; the
     * heater pins D2/D3 are INT4/INT5, so that would make the emulator 100x slower. The firmware uses no INTn. */
    for (uint8_t i = 0; i < 8; i++)
        avr_extint_set_strict_lvl_trig(avr, i, 0);

    if (opt.trace_path) {
        trace = fopen(opt.trace_path, "w");
        if (!trace) { perror(opt.trace_path); return 2; }
    }
    for (int w = 0; w < NW; w++) {
        temp_c[w] = opt.t_amb;
        mcp[w].present = w < opt.sensors;
        mcp[w].next_conv_s = 0.32;
        mcp[w].id_hi = (mcp9601_mask >> w) & 1 ? 0x41 : 0x40;
    }

    /* UART0 <-> pty */
    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~AVR_UART_FLAG_STDIO;
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), uart_out_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), uart_xon_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), uart_xoff_hook, NULL);
    sma_decoder_init(&host_dec);
    sma_decoder_init(&mcu_dec);
    pty_open();

    /* I2C, HX711, busy pin */
    twi_in = avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), twi_hook, NULL);
    hx_dout = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('A'), 0);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('A'), 1), hx_sck_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 7), busy_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 0), scl_hook, NULL);
    hx_set_dout(1);
    hx_restart(0.0); /* power-up: the first conversions settle */
    for (int k = 0; k < nfaults; k++) {
        char kind[16];
        int w;
        if (sscanf(faults[k], "%15[^:]:%d", kind, &w) != 2 || fault_cmd(kind, w, "1") != 0) {
            fprintf(stderr, "bad --fault %s\n", faults[k]);
            return 2;
        }
    }

    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);
    signal(SIGPIPE, SIG_IGN);

    tracef("boot elf %s", opt.elf);
    printf("PTY %s\n", pty_name);
    fflush(stdout);

    clock_gettime(CLOCK_MONOTONIC, &wall0);
    uint64_t next_slice = SLICE_CYCLES;
    unsigned slices = 0;
    const double dt = (double)SLICE_CYCLES / F_CPU;
    while (!quit && !stop_requested) {
        if (emu_s() < boot_until_s) {
            cycle_base += SLICE_CYCLES; /* the bootloader runs: the sketch does not, time does */
            slept_cycles += SLICE_CYCLES;
        } else {
            int st = avr_run(avr);
            run_calls++;
            if (st == cpu_Done || st == cpu_Crashed) {
                tracef("mcu %s", st == cpu_Done ? "stopped" : "crashed");
                fprintf(stderr, "firmware %s at pc 0x%x\n", st == cpu_Done ? "stopped" : "crashed", avr->pc);
                break;
            }
        }
        while (now_cycles() >= next_slice) {
            next_slice += SLICE_CYCLES;
            double t = emu_s();
            model_step(dt);
            mcp_step(t);
            hx_step(t);
            pty_io();
            window_step();
            dtr_poll(); /* every slice: a real board resets the moment DTR changes */
            if (++slices % 40 == 0) /* every 10 ms */
                stdin_poll();
            if (opt.speed > 0) {
                double ahead = t / opt.speed - wall_s();
                if (ahead > 0.0005) {
                    struct timespec ts = {0, (long)(ahead * 1e9)};
                    nanosleep(&ts, NULL);
                }
            }
        }
    }
    tracef("exit");
    print_stats();
    if (trace) fclose(trace);
    close(pty_master);
    close(pty_slave);
    return 0;
}
