/* mpu6050: see mpu6050.h. */
#include "mpu6050.h"

#include <math.h>
#include <stdint.h>
#include <string.h>

#include "avr_twi.h"
#include "sim_irq.h"

#define MPU_ADDR          0x68
#define REG_GYRO_CONFIG   0x1B
#define REG_ACCEL_XOUT_H  0x3B   /* first sensor data register (read-only) */
#define REG_GYRO_XOUT_H   0x43
#define REG_GYRO_ZOUT_L   0x48   /* last sensor data register */
#define REG_PWR_MGMT_1    0x6B
#define REG_WHO_AM_I      0x75
#define PWR_SLEEP         0x40
#define N_REGS            128

static const double LSB_PER_DEG_S[4] = { 131.0, 65.5, 32.8, 16.4 };   /* by FS_SEL */

static struct {
	avr_irq_t *irq;                /* [TWI_IRQ_INPUT] to the AVR, [TWI_IRQ_OUTPUT] from it */
	uint8_t reg[N_REGS];           /* configuration registers as written */
	uint8_t sample[N_REGS];        /* what a read returns: reg, plus the sensor data latched */
	uint8_t pointer;
	int selected, reading, index;
	double rate[3];                /* rad/s */
	avr_t *avr;
	uint64_t unplug_at;            /* cycle; 0: never */
} M;

static void latch_sample(void)
{
	memcpy(M.sample, M.reg, sizeof M.sample);
	if (M.reg[REG_PWR_MGMT_1] & PWR_SLEEP)
		return;                    /* asleep: the sensor registers stay 0 */
	double lsb_per_rad_s = LSB_PER_DEG_S[(M.reg[REG_GYRO_CONFIG] >> 3) & 3] * 180.0 / M_PI;
	for (int axis = 0; axis < 3; axis++) {
		double raw = round(M.rate[axis] * lsb_per_rad_s);
		int16_t v = raw > 32767.0 ? 32767 : raw < -32768.0 ? -32768 : (int16_t)raw;
		M.sample[REG_GYRO_XOUT_H + 2 * axis] = (uint8_t)((uint16_t)v >> 8);
		M.sample[REG_GYRO_XOUT_H + 2 * axis + 1] = (uint8_t)v;
	}
}

static void reply(uint8_t msg, uint8_t addr, uint8_t data)
{
	avr_raise_irq(M.irq + TWI_IRQ_INPUT, avr_twi_irq_msg(msg, addr, data));
}

/* one bus event from the AVR's TWI master (simavr's avr_twi message protocol) */
static void bus_event(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq; (void)param;
	avr_twi_msg_irq_t v = { .u.v = value };
	uint8_t msg = v.u.twi.msg, addr = v.u.twi.addr;
	if (M.unplug_at && M.avr->cycle >= M.unplug_at)
		return;                    /* unplugged: no ACK, the master reads NACKs */
	if (msg & TWI_COND_STOP)
		M.selected = 0;
	if (msg & TWI_COND_START) {      /* (repeated) start with SLA+R/W */
		M.selected = (addr >> 1) == MPU_ADDR;
		M.reading = addr & 1;
		M.index = 0;
		if (!M.selected)
			return;
		if (M.reading)
			latch_sample();
		reply(TWI_COND_ACK, addr, 1);
		return;
	}
	if (!M.selected)
		return;
	if ((msg & TWI_COND_WRITE) && !M.reading) {
		reply(TWI_COND_ACK, addr, 1);
		if (M.index++ == 0)
			M.pointer = v.u.twi.data & (N_REGS - 1);
		else {
			int read_only = M.pointer == REG_WHO_AM_I ||
			                (M.pointer >= REG_ACCEL_XOUT_H && M.pointer <= REG_GYRO_ZOUT_L);
			if (!read_only)
				M.reg[M.pointer] = v.u.twi.data;
			M.pointer = (M.pointer + 1) & (N_REGS - 1);
		}
	}
	if ((msg & TWI_COND_READ) && M.reading) {
		reply(TWI_COND_READ, addr, M.sample[M.pointer]);
		M.pointer = (M.pointer + 1) & (N_REGS - 1);
	}
}

static const char *irq_names[2] = { [TWI_IRQ_INPUT] = "8>mpu6050.out", [TWI_IRQ_OUTPUT] = "32<mpu6050.in" };

void mpu6050_init(avr_t *avr)
{
	uint64_t unplug_at = M.unplug_at;
	memset(&M, 0, sizeof M);
	M.avr = avr;
	M.unplug_at = unplug_at;
	M.reg[REG_PWR_MGMT_1] = PWR_SLEEP;
	M.reg[REG_WHO_AM_I] = MPU_ADDR;
	M.irq = avr_alloc_irq(&avr->irq_pool, 0, 2, irq_names);
	avr_irq_register_notify(M.irq + TWI_IRQ_OUTPUT, bus_event, NULL);
	avr_connect_irq(M.irq + TWI_IRQ_INPUT, avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT));
	avr_connect_irq(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), M.irq + TWI_IRQ_OUTPUT);
}

void mpu6050_unplug_at(uint64_t cycle) { M.unplug_at = cycle; }

void mpu6050_set_rate(double x_rad_s, double y_rad_s, double z_rad_s)
{
	M.rate[0] = x_rad_s;
	M.rate[1] = y_rad_s;
	M.rate[2] = z_rad_s;
}
