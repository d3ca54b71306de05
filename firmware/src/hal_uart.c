/* hal_uart for the ATmega328P: U2X mode, 8N1. */
#include "hal_uart.h"

#include <avr/interrupt.h>
#include <avr/io.h>

static volatile uint8_t rx_buf[HAL_UART_RX_SIZE];
static volatile uint8_t rx_head, rx_tail;     /* ISR writes head, main reads tail */
static volatile uint8_t tx_buf[HAL_UART_TX_SIZE];
static volatile uint8_t tx_head, tx_tail;     /* main writes head, ISR reads tail */
static volatile uint8_t tx_held;
static volatile uint16_t errors;

void hal_uart_init(uint32_t baud)
{
    UCSR0A = _BV(U2X0);
    UBRR0 = (uint16_t)((F_CPU / 8UL + baud / 2) / baud - 1);
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
}

ISR(USART_RX_vect)
{
    uint8_t status = UCSR0A;
    uint8_t c = UDR0;
    uint8_t next = (uint8_t)((rx_head + 1) & (HAL_UART_RX_SIZE - 1));
    if (status & (_BV(DOR0) | _BV(FE0)))
        errors++;
    if (next == rx_tail) {
        errors++;
        return;
    }
    rx_buf[rx_head] = c;
    rx_head = next;
}

ISR(USART_UDRE_vect)
{
    if (tx_tail == tx_head) {
        UCSR0B &= (uint8_t)~_BV(UDRIE0);
        return;
    }
    UDR0 = tx_buf[tx_tail];
    tx_tail = (uint8_t)((tx_tail + 1) & (HAL_UART_TX_SIZE - 1));
}

int16_t hal_uart_getc(void)
{
    if (rx_tail == rx_head)
        return -1;
    uint8_t c = rx_buf[rx_tail];
    rx_tail = (uint8_t)((rx_tail + 1) & (HAL_UART_RX_SIZE - 1));
    return c;
}

uint8_t hal_uart_rx_pending(void) { return (uint8_t)((rx_head - rx_tail) & (HAL_UART_RX_SIZE - 1)); }

uint8_t hal_uart_tx_free(void)
{
    return (uint8_t)(HAL_UART_TX_SIZE - 1 - ((tx_head - tx_tail) & (HAL_UART_TX_SIZE - 1)));
}

void hal_uart_write(const uint8_t *data, uint8_t n)
{
    for (uint8_t i = 0; i < n; i++) {
        tx_buf[tx_head] = data[i];
        tx_head = (uint8_t)((tx_head + 1) & (HAL_UART_TX_SIZE - 1));
    }
    uint8_t s = SREG;
    cli();
    if (!tx_held)
        UCSR0B |= _BV(UDRIE0);
    SREG = s;
}

void hal_uart_tx_hold(uint8_t hold)
{
    uint8_t s = SREG;
    cli();
    tx_held = hold;
    if (hold)
        UCSR0B &= (uint8_t)~_BV(UDRIE0);
    else if (tx_tail != tx_head)
        UCSR0B |= _BV(UDRIE0);
    SREG = s;
}

uint16_t hal_uart_errors(void)
{
    uint8_t s = SREG;
    cli();
    uint16_t e = errors;
    SREG = s;
    return e;
}
