/* plant_link: full-peripheral runs of the kappa firmware, the plant on the host.
 *
 *   kappa-simavr --plant-socket PATH [--plant-period CYCLES] [--plant-board-params N] ... firmware.elf
 *
 * The harness connects to the Unix stream socket PATH (the host listens first). Every CYCLES
 * cycles of emulated time (default 8000 = 0.5 ms) it stops the AVR and sends one record of what
 * the firmware drove on the H-bridge pins over that period, then waits for the host's answer:
 * the encoder count to reach over the next period, which it plays out as quadrature edges on
 * PD2 (A, INT0) and PD3 (B, INT1), evenly spaced. Lockstep, so a run is deterministic.
 *
 *   harness -> host  (24 bytes + 4 N, little-endian)
 *     u64 cycle         end of the period
 *     f64 drive         integral over the period of duty * (dir1 - dir2), in cycles:
 *                       dir1 = PB0 (D8), dir2 = PB2 (D10) pin levels; duty = OCR1A / (ICR1 + 1)
 *                       while OC1A (PB1, D9) is connected, else 0 (see drive_now());
 *                       drive / period is the signed mean duty in [-1, 1]
 *     u32 period        cycles in the period
 *     i32 count         encoder count the pins show now (harness side, x4 decoding)
 *     f32 board[N]      with --plant-board-params N: the firmware's board parameter table as it
 *                       is in RAM now (the last N floats of its `params` object, found in the
 *                       ELF's symbol table; zeros if absent), so the plant's motor follows the
 *                       board's motor_* parameters within one plant period of a change
 *   host -> harness  (12 bytes)
 *     i32 target        count to reach over the next period
 *     f64 rate          arm rate [rad/s] at the end of the period: the z rate of the MPU-6050
 *                       model (mpu6050.h) from now on, if --mpu6050 is given
 * A closed socket ends the lockstep (the firmware runs on with the encoder still).
 */
#ifndef KAPPA_PLANT_LINK_H
#define KAPPA_PLANT_LINK_H

#include "sim_avr.h"

/* argv handling: returns how many arguments (1 or 2) it consumed, 0 if `arg` is not its own */
int plant_link_option(const char *arg, const char *value);
/* after avr_init/avr_load_firmware; does nothing unless --plant-socket was given */
void plant_link_init(avr_t *avr, const char *elf);
int plant_link_enabled(void);

#endif
