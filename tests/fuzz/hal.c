#include "hal.h"

#include <string.h>

#include <avr/eeprom.h>
#include <avr/io.h>
#include <avr/wdt.h>

#include "checker.h"
#include "config.h"
#include "motor.h"
#include "timebase.h"
#include "uart.h"
#if FUZZ_SELFTEST_BUG
#include "protocol.h"
#include "state.h"
#include "wire.h"
#endif

#define TS_PER_MS 2000u /* Timer1 timestamps: 0.5 us */

hal_board hal;
uint8_t hal_eeprom[HAL_EEPROM_SIZE];
volatile uint8_t MCUSR;

/* ---- UART: RX ring as uart.c's (one slot stays free), TX ring of 256 ---- */
static uint8_t rx_buf[UART_RX_SIZE];
volatile uint8_t uart_rx_head, uart_rx_tail;
volatile uint8_t uart_tx_ring[UART_TX_SIZE];
static uint8_t tx_head, tx_tail;
static uint8_t rx_overflow_new;

void hal_reset(uint32_t start_ms)
{
    int16_t stuck = hal.eeprom_stuck;
    memset(&hal, 0, sizeof hal);
    hal.eeprom_stuck = stuck;
    hal.ms = start_ms;
    hal.wdt_period = 0xFF;
    uart_rx_head = uart_rx_tail = 0;
    tx_head = tx_tail = 0;
    rx_overflow_new = 0;
}

void hal_rx_push(uint8_t c)
{
    uint8_t next = (uint8_t)((uart_rx_head + 1u) & (UART_RX_SIZE - 1u));
    if (next == uart_rx_tail) {
        hal.rx_overflows++;
        rx_overflow_new = 1;
        return;
    }
    rx_buf[uart_rx_head] = c;
    uart_rx_head = next;
}

#if FUZZ_SELFTEST_BUG == 2
/* Deliberate bug for `make fuzz-selftest`: a CAL_TARE frame is handled with
 * the motor and the loops hidden from the firmware (as if BUSY() were
 * false); hal_selftest_restore puts them back. */
static uint8_t st_frame[UART_RX_SIZE];
static size_t st_n;
static fw_state st_keep;
static uint8_t st_hidden;

static void selftest_rx(uint8_t c)
{
    uint8_t pkt[UART_RX_SIZE];
    int k;
    if (c != 0) {
        if (st_n < sizeof st_frame) {
            st_frame[st_n++] = c;
        }
        return;
    }
    k = wire_cobs_decode(st_frame, st_n, pkt, sizeof pkt);
    st_n = 0;
    if (k == 4 && pkt[0] == FW_CMD_CAL_TARE) {
        st_keep = g;
        st_hidden = 1;
        g.duty = 0;
        g.duty_cmd = 0;
        g.speed_loop = 0;
        g.force_loop = 0;
    }
}

void hal_selftest_restore(void)
{
    if (st_hidden) {
        g.duty = st_keep.duty;
        g.duty_cmd = st_keep.duty_cmd;
        g.speed_loop = st_keep.speed_loop;
        g.force_loop = st_keep.force_loop;
        st_hidden = 0;
    }
}
#endif

uint8_t uart_getc(uint8_t *c)
{
    if (uart_rx_tail == uart_rx_head) {
        return 0;
    }
    *c = rx_buf[uart_rx_tail];
    uart_rx_tail = (uint8_t)((uart_rx_tail + 1u) & (UART_RX_SIZE - 1u));
    chk_rx(*c);
#if FUZZ_SELFTEST_BUG == 2
    selftest_rx(*c);
#endif
    return 1;
}

uint16_t uart_rx_overflows(void)
{
    return hal.rx_overflows;
}

uint8_t uart_rx_overflowed(void)
{
    uint8_t v = rx_overflow_new;
    rx_overflow_new = 0;
    return v;
}

uint8_t uart_tx_head(void)
{
    return tx_head;
}

uint8_t uart_tx_free(void)
{
    return (uint8_t)(UART_TX_SIZE - 1u - (uint8_t)(tx_head - tx_tail));
}

uint8_t hal_tx_room(void)
{
    return uart_tx_free();
}

#if FUZZ_SELFTEST_BUG == 1
/* Deliberate bug for `make fuzz-selftest`: the SET_FORCE ACK the host sees
 * has the set-point's lowest mantissa bit flipped, CRC and COBS redone (a
 * well-formed but wrong reply). */
static size_t selftest_corrupt(uint8_t *f, size_t n)
{
    uint8_t pkt[256];
    int k = wire_cobs_decode(f + 1, n - 2, pkt, sizeof pkt);
    if (k == 2 + 5 + 2 && pkt[0] == FW_MSG_ACK && pkt[2] == FW_CMD_SET_FORCE) {
        pkt[3] ^= 1u;
        return wire_frame(pkt[0], pkt[1], pkt + 2, 5, f);
    }
    return n;
}
#endif

/* proto_queue has written one whole frame from the old head on. */
void uart_tx_commit(uint8_t new_head)
{
    uint8_t frame[UART_TX_SIZE + 8];
    uint8_t n = (uint8_t)(new_head - tx_head), i;
    if (n == 0 || n > uart_tx_free()) {
        chk_fail("TX ring: a frame of %u bytes committed with %u free", n, uart_tx_free());
    }
    for (i = 0; i < n; i++) {
        frame[i] = uart_tx_ring[(uint8_t)(tx_head + i)];
    }
    tx_head = new_head;
#if FUZZ_SELFTEST_BUG == 1
    chk_tx(frame, selftest_corrupt(frame, n));
#else
    chk_tx(frame, n);
#endif
}

/* The UDRE interrupt: up to n bytes leave the ring. */
static void tx_send(unsigned n)
{
    while (n-- && tx_tail != tx_head) {
        tx_tail++;
    }
}

/* ---- clocks and sensors ---- */

uint32_t ts_now(void)
{
    return hal.ms * TS_PER_MS;
}

static int64_t floor_div(int64_t a, int64_t b)
{
    return a / b - (a % b != 0 && (a < 0) != (b < 0));
}

/* The shaft turns for `ticks` timestamp ticks from ts0 at its speed; the
 * last edge is where the position crossed its last whole count. */
static void encoder_move(hal_encoder *e, uint32_t ts0, uint32_t ticks)
{
    int64_t p0 = e->pos_mc, p1 = p0 + (int64_t)e->v * ticks / TS_PER_MS;
    int64_t c0 = floor_div(p0, 1000), c1 = floor_div(p1, 1000);
    if (c1 != c0) {
        int64_t edge = (c1 > c0 ? c1 : c1 + 1) * 1000;
        e->t_edge = ts0 + (uint32_t)((edge - p0) * ticks / (p1 - p0));
        e->count = (int32_t)((uint32_t)e->count + (uint32_t)(c1 - c0));
    }
    e->pos_mc = p1;
}

void hal_tick(void)
{
    uint32_t ts0 = ts_now();
    int i;
    hal.ms++;
    for (i = 0; i < ENC_N; i++) {
        encoder_move(&hal.enc[i], ts0, TS_PER_MS);
    }
    tx_send(HAL_TX_BYTES_PER_MS);
}

void encoder_read(uint8_t i, enc_raw *out)
{
    if (i >= ENC_N) {
        chk_fail("encoder_read(%u): no such encoder", i);
    }
    out->count = hal.enc[i].count;
    out->t = hal.enc[i].t_edge;
    out->errors = 0;
}

uint16_t force_sample(void)
{
    chk_adc(hal.adc);
    return hal.adc;
}

/* ---- actuators ---- */

/* The H-bridge's 8-bit PWM: the duty rounded to 1/255, as q15. */
int16_t motor_set(int16_t duty)
{
    int32_t mag = duty < 0 ? -(int32_t)duty : duty;
    int32_t d8, applied;
    if (mag > 32767) {
        mag = 32767;
    }
    d8 = (mag * 255 + 16383) / 32767;
    applied = (d8 * 32767 + 127) / 255;
    hal.motor_cmd = duty;
    hal.motor_applied = (int16_t)(duty < 0 ? -applied : applied);
    return hal.motor_applied;
}

void hal_servo_init(uint16_t us)
{
    hal.servo_us = us;
}

void servo_write(uint16_t us)
{
    hal.servo_us = us;
}

/* ---- watchdog, EEPROM ---- */

void wdt_enable(uint8_t period)
{
    hal.wdt_period = period;
}

void wdt_disable(void)
{
    hal.wdt_period = 0xFF;
}

/* The firmware's waiting loops reset the watchdog on each pass: the UART
 * sends one byte meanwhile. */
void wdt_reset(void)
{
    tx_send(1);
}

static uintptr_t ee_addr(const void *p, size_t n)
{
    uintptr_t a = (uintptr_t)p;
    if (a > HAL_EEPROM_SIZE || n > HAL_EEPROM_SIZE - a) {
        chk_fail("EEPROM access of %zu bytes at %#lx: beyond the %u bytes", n, (unsigned long)a,
                 HAL_EEPROM_SIZE);
    }
    return a;
}

void eeprom_read_block(void *dst, const void *src, size_t n)
{
    memcpy(dst, hal_eeprom + ee_addr(src, n), n);
}

void eeprom_update_byte(uint8_t *addr, uint8_t value)
{
    uintptr_t a = ee_addr(addr, 1);
    hal.eeprom_writes++;
    if ((int32_t)a != hal.eeprom_stuck) {
        hal_eeprom[a] = value;
    }
}
