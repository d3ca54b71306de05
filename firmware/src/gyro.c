/* gyro: see gyro.h. Register numbers from the MPU-6000/6050 register map, rev. 4.2. */
#include "gyro.h"

#include "hal_twi.h"

#define MPU_ADDR 0x68
#define MPU_CONFIG 0x1A
#define MPU_GYRO_CONFIG 0x1B
#define MPU_GYRO_XOUT_H 0x43
#define MPU_PWR_MGMT_1 0x6B
#define RAD_PER_LSB (0.017453292f / 131.0f)   /* +-250 deg/s: 131 LSB per deg/s */

uint8_t gyro_init(void)
{
    static const uint8_t wake = 0x01;   /* out of sleep, clock from the x gyro PLL */
    static const uint8_t dlpf = 0x01;   /* 188 Hz bandwidth, about 2 ms delay */
    static const uint8_t range = 0x00;  /* +-250 deg/s */
    hal_twi_init();
    uint8_t err = hal_twi_write(MPU_ADDR, MPU_PWR_MGMT_1, &wake, 1);
    if (!err)
        err = hal_twi_write(MPU_ADDR, MPU_CONFIG, &dlpf, 1);
    if (!err)
        err = hal_twi_write(MPU_ADDR, MPU_GYRO_CONFIG, &range, 1);
    return err;
}

uint8_t gyro_read(uint8_t axis, float *rate)
{
    uint8_t raw[2];
    if (axis > 2 || hal_twi_read(MPU_ADDR, (uint8_t)(MPU_GYRO_XOUT_H + 2 * axis), raw, 2))
        return 1;
    *rate = (float)(int16_t)((uint16_t)(raw[0] << 8) | raw[1]) * RAD_PER_LSB;
    return 0;
}
