/* hal_uart: UART0 with interrupt-driven receive and transmit rings. */
#ifndef HAL_UART_H
#define HAL_UART_H

#include <stdint.h>

#define HAL_UART_RX_SIZE 64u    /* power of two */
#define HAL_UART_TX_SIZE 128u   /* power of two */

void hal_uart_init(uint32_t baud);
int16_t hal_uart_getc(void);              /* next received byte, or -1 */
uint8_t hal_uart_rx_pending(void);        /* bytes waiting */
uint8_t hal_uart_tx_free(void);           /* room in the transmit ring */
void hal_uart_write(const uint8_t *data, uint8_t n);   /* caller checked hal_uart_tx_free */
/* Pause/resume the transmit interrupt (receive stays on): used around the timed step so
 * the cycle count holds no transmit work. */
void hal_uart_tx_hold(uint8_t hold);
uint16_t hal_uart_errors(void);           /* overrun/framing errors and receive-ring overflows */

#endif
