/* gyro: MPU6050 angular rate over TWI (address 0x68, +-250 deg/s range, 188 Hz DLPF). */
#ifndef KAPPA_GYRO_H
#define KAPPA_GYRO_H

#include <stdint.h>

uint8_t gyro_init(void);                        /* 0 if the sensor answered */
uint8_t gyro_read(uint8_t axis, float *rate);   /* axis 0 x, 1 y, 2 z; rate [rad/s]; 0 if ok */

#endif
