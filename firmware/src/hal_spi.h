/* hal_spi: the SPI master (MCP2515 CAN controller) and the controller's CS and INT pins.
 *
 * Pins (Arduino UNO): SCK PB5 (D13), MISO PB4 (D12), MOSI PB3 (D11), CS PD7 (D7), INT PD6 (D6,
 * PCINT22, active low). PB2 (D10, the AVR's SS) must stay an output for master mode; it is the
 * H-bridge's IN2 pin (hal_pwm), so shields that hard-wire CS to D10 or D9 need re-wiring (see
 * firmware/PROTOCOL_CAN.md). Mode 0, F_CPU/2 = 8 MHz (the MCP2515 allows 10 MHz).
 *
 * The INT pin's pin-change interrupt calls can_link_on_interrupt() (can_link.h) while the pin
 * is low; it exists only in builds with KAPPA_CAN=1. Main-loop SPI transactions mask it
 * (hal_can_irq_mask) so an interrupt never splits a transaction. On the host the same functions
 * are provided by firmware/host/mcp2515_model.c (a register-level model of the chip). */
#ifndef HAL_SPI_H
#define HAL_SPI_H

#include <stdint.h>

void hal_spi_init(void);               /* pins, SPI master; CS high; INT input, interrupt off */
void hal_spi_select(void);             /* CS low: a transaction starts */
void hal_spi_deselect(void);           /* CS high: it ends */
uint8_t hal_spi_transfer(uint8_t out); /* one byte out, one byte in */

uint8_t hal_can_int_active(void);      /* 1 while the INT pin is low (the MCP2515 has news) */
void hal_can_irq_enable(uint8_t on);   /* the INT pin's pin-change interrupt on/off */
void hal_can_irq_mask(uint8_t masked); /* hold it back around main-loop transactions */

#endif
