/* mpu6050: an InvenSense MPU-6050 on the emulated board's TWI bus (address 0x68).
 *
 *   kappa-simavr --mpu6050 [--mpu6050-unplug CYCLE] ... firmware.elf
 *
 * What the firmware's gyro driver (firmware/src/gyro.c) relies on, after the MPU-6000/6050
 * register map (rev. 4.2):
 *   - a write sets the register pointer (first byte after SLA+W), then writes registers from it;
 *     a read returns registers from the pointer; both auto-increment;
 *   - after power-up PWR_MGMT_1 = 0x40 (SLEEP): the sensor registers read 0 until the firmware
 *     clears SLEEP;
 *   - GYRO_CONFIG FS_SEL (bits 4:3) sets the scale: 131, 65.5, 32.8, 16.4 LSB per deg/s;
 *   - a read transaction returns one sample for all its bytes (the device's burst-read latch);
 *   - WHO_AM_I (0x75) = 0x68.
 * The rates come from the plant (plant_link.c calls mpu6050_set_rate each period); without a
 * plant link they are 0. Not modelled: the digital low-pass filter's delay (CONFIG is stored
 * only), the sample-rate divider, noise and bias, the accelerometer and temperature (read 0).
 * Without --mpu6050 nothing answers at 0x68: every transfer is NACKed, as with an unplugged
 * sensor; --mpu6050-unplug makes it so from that cycle on (a wire coming loose).
 */
#ifndef KAPPA_MPU6050_H
#define KAPPA_MPU6050_H

#include "sim_avr.h"

/* attach the model to the AVR's TWI (after avr_init) */
void mpu6050_init(avr_t *avr);
/* from this cycle on the device answers nothing (0: never) */
void mpu6050_unplug_at(uint64_t cycle);
/* angular rate about the sensor's x, y, z axes [rad/s], from the next read transaction on */
void mpu6050_set_rate(double x_rad_s, double y_rad_s, double z_rad_s);

#endif
