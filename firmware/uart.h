/* UART0: 1 Mbaud (U2X, UBRR0 = 1), interrupt-driven RX and TX ring buffers. */
#ifndef FW_UART_H
#define FW_UART_H
#include <stdint.h>

void uart_init(void);
/* Next received byte into *c; 0 when none. */
uint8_t uart_getc(uint8_t *c);
extern volatile uint8_t uart_rx_head, uart_rx_tail;
static inline uint8_t uart_rx_pending(void)
{
    return uart_rx_head != uart_rx_tail;
}
/* Free bytes in the TX ring. */
uint8_t uart_tx_free(void);
/* Queues n bytes; the caller has checked uart_tx_free() >= n. */
void uart_write(const uint8_t *p, uint8_t n);
/* Direct writes for frame encoders (protocol.c): write byte k of a frame at
 * uart_tx_ring[(uint8_t)(uart_tx_head() + k)], then uart_tx_commit(). The
 * ring is 256 bytes so that uint8_t indices wrap by themselves. */
extern volatile uint8_t uart_tx_ring[];
uint8_t uart_tx_head(void);
void uart_tx_commit(uint8_t new_head);
/* RX bytes lost because the RX ring was full (wraps). */
uint16_t uart_rx_overflows(void);
/* 1 when bytes were lost since the last call. */
uint8_t uart_rx_overflowed(void);
#endif
