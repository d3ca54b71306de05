/* app: the protocol's application layer: dispatch of host requests, replies, telemetry. */
#ifndef KAPPA_APP_H
#define KAPPA_APP_H

#include <stdint.h>

void app_init(uint8_t eeprom_status, uint8_t reset_cause);
/* One pass of the main loop's work; returns 1 if more work is pending (do not sleep). */
uint8_t app_poll(void);

#endif
