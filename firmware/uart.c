#include "uart.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "config.h"
#include "protocol.h"

#define RX_MASK ((uint8_t)(UART_RX_SIZE - 1u))
#define TX_MASK ((uint8_t)(UART_TX_SIZE - 1u))

static volatile uint8_t rx_buf[UART_RX_SIZE];
volatile uint8_t uart_rx_head, uart_rx_tail;
#define rx_head uart_rx_head
#define rx_tail uart_rx_tail
#if UART_TX_SIZE != 256u
#error "UART_TX_SIZE must be 256 (uint8_t indices wrap)"
#endif
volatile uint8_t uart_tx_ring[UART_TX_SIZE];
#define tx_buf uart_tx_ring
static volatile uint8_t tx_head, tx_tail;
static volatile uint16_t rx_overflow;
static volatile uint8_t rx_overflow_new;

void uart_init(void)
{
    /* simavr latches the baud rate on the UBRR0L write: U2X first.
     * UCSR0B is written once, with TXEN0 set (simavr quirk). */
    UCSR0A = (uint8_t)(1u << U2X0);
    UBRR0H = 0;
    UBRR0L = (uint8_t)(F_CPU / (8000UL * FW_KBAUD) - 1u); /* 16 MHz / (8 * (1 + 1)) = 1 Mbaud */
    UCSR0C = (uint8_t)((1u << UCSZ01) | (1u << UCSZ00)); /* 8N1 */
    UCSR0B = (uint8_t)((1u << RXEN0) | (1u << TXEN0) | (1u << RXCIE0));
}

ISR(USART_RX_vect)
{
    uint8_t c = UDR0;
    uint8_t h = rx_head;
    uint8_t n = (uint8_t)((h + 1u) & RX_MASK);
    if (n != rx_tail) {
        rx_buf[h] = c;
        rx_head = n;
    } else {
        rx_overflow++;
        rx_overflow_new = 1;
    }
}

ISR(USART_UDRE_vect)
{
    uint8_t t = tx_tail;
    if (t == tx_head) {
        UCSR0B = (uint8_t)((1u << RXEN0) | (1u << TXEN0) | (1u << RXCIE0));
        return;
    }
    UDR0 = tx_buf[t];
    tx_tail = (uint8_t)((t + 1u) & TX_MASK);
}

uint8_t uart_getc(uint8_t *c)
{
    uint8_t t = rx_tail;
    if (t == rx_head) {
        return 0;
    }
    *c = rx_buf[t];
    rx_tail = (uint8_t)((t + 1u) & RX_MASK);
    return 1;
}

uint8_t uart_tx_free(void)
{
    return (uint8_t)(TX_MASK - ((uint8_t)(tx_head - tx_tail) & TX_MASK));
}

void uart_write(const uint8_t *p, uint8_t n)
{
    uint8_t h = tx_head;
    while (n--) {
        tx_buf[h] = *p++;
        h = (uint8_t)((h + 1u) & TX_MASK);
    }
    tx_head = h;
    /* UDRIE0 on; TXEN0 always stays set in the written value */
    UCSR0B = (uint8_t)((1u << RXEN0) | (1u << TXEN0) | (1u << RXCIE0) | (1u << UDRIE0));
}

uint8_t uart_tx_head(void)
{
    return tx_head;
}

void uart_tx_commit(uint8_t new_head)
{
    __asm__ __volatile__("" ::: "memory"); /* ring writes before the head moves */
    tx_head = new_head;
    UCSR0B = (uint8_t)((1u << RXEN0) | (1u << TXEN0) | (1u << RXCIE0) | (1u << UDRIE0));
}

uint16_t uart_rx_overflows(void)
{
    uint16_t v;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { v = rx_overflow; }
    return v;
}

uint8_t uart_rx_overflowed(void)
{
    uint8_t v;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        v = rx_overflow_new;
        rx_overflow_new = 0;
    }
    return v;
}
