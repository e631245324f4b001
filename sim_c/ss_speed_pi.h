/* The rig firmware's motor speed PI (firmware/control.c speed_pi), for models
 * with the DC-motor drive: the host runs rig sweeps in motor RPM at C speed.
 *
 * Every control period dt (the firmware's 1 kHz step) the controller reads the
 * motor speed w[0], moves its ramped set-point towards the set-point by at most
 * ramp * dt, and computes duty = kp e + i with e = ramp_sp - RPM(w[0]),
 * saturated to -1..1; the integral i += ki e dt (clamped to -1..1) is frozen
 * while the output saturates in the direction e pushes it. The duty, rounded to
 * the Uno's 8-bit PWM when pwm_levels = 255 (motor_set), is held for the
 * steps_per_tick model steps of the period.
 *
 * The firmware reads the motor speed from encoder edge timing; this reads the
 * model's exact speed (sensor effects belong to the plant, hil/plant).
 * Unused by the firmware: --gc-sections drops it from the board images.
 */
#ifndef SS_SPEED_PI_H
#define SS_SPEED_PI_H

#include "ss_config.h"
#include "ss_model.h"

typedef struct {
    ss_real kp;              /* duty/RPM (firmware SPEED_KP) */
    ss_real ki;              /* duty/(RPM s) (SPEED_KI) */
    ss_real ramp;            /* set-point rate limit, RPM/s (SPEED_RAMP) */
    ss_real dt;              /* control period, s */
    uint32_t steps_per_tick; /* model steps per control period, >= 1 */
    uint16_t pwm_levels;     /* duty quantised to 1/pwm_levels; 0: not quantised */
    /* state */
    ss_real setpoint;  /* RPM */
    ss_real ramp_sp;   /* ramped set-point, RPM */
    ss_real integ;     /* integral, duty */
    ss_real duty;      /* duty applied during the last period, -1..1 */
    uint8_t saturated; /* the last period's output saturated */
} ss_speed_pi;

/* Gains, period and quantisation; the state starts from rest (all zero). */
void ss_speed_pi_init(ss_speed_pi *c, ss_real kp, ss_real ki, ss_real ramp, ss_real dt,
                      uint32_t steps_per_tick, uint16_t pwm_levels);

/* One control period: update the PI from the model's motor speed, apply the duty
 * (ss_model_set_input with the model's current normal force) and step the model. */
void ss_speed_pi_tick(ss_speed_pi *c, ss_model *m);

/* n_ticks control periods. */
void ss_speed_pi_run(ss_speed_pi *c, ss_model *m, uint32_t n_ticks);

/* n_rec records of ticks_per_rec periods each: after each, the state x
 * (2n + 4 values, row-major in xs) and the duty of the last period. */
void ss_speed_pi_record(ss_speed_pi *c, ss_model *m, uint32_t n_rec, uint32_t ticks_per_rec,
                        ss_real *xs, ss_real *duty);

#endif
