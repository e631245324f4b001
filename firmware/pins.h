/* The Uno's pin map and timer use, in one place. The simulated board (hil/)
 * wires its virtual rig to these same definitions.
 *
 *  what                      Uno pin  AVR    peripheral
 *  motor PWM forward         D6       PD6    Timer0 OC0A, fast PWM, clk/1: 62.5 kHz, 8 bit
 *  motor PWM reverse         D5       PD5    Timer0 OC0B (BTS7960 LPWM; L298N: IN2, see config.h)
 *  H-bridge enable           D7       PD7    output (BTS7960 R_EN + L_EN; L298N: IN1)
 *  brake servo               D9       PB1    Timer1 OC1A, mode 14, clk/8: 50 Hz, 0.5 us steps
 *  force sensor (amplifier)  A0       PC0    ADC0, AVcc reference
 *  motor encoder A / B       D2 / D3  PD2/3  INT0 / INT1, any edge (x4 decoding)
 *  rotor-1 encoder A / B     A1 / A2  PC1/2  PCINT9 / PCINT10 (PCINT1 vector, x4)
 *  status LED                D13      PB5    output
 *  control loop tick         -        -      Timer2 CTC, clk/64, OCR2A = 249: 1 kHz
 *                                            (FW_RIG_CONTROL_HZ, protocol.h)
 *  edge timestamps           -        -      Timer1 count (2 MHz) + its overflow count
 */
#ifndef FW_PINS_H
#define FW_PINS_H

/* Port, pin and data-direction registers are named by letter and bit so that
 * the host-side simulated board can map them without avr/io.h. */
#define PIN_MOTOR_FWD_PORT 'D'
#define PIN_MOTOR_FWD_BIT 6
#define PIN_MOTOR_REV_PORT 'D'
#define PIN_MOTOR_REV_BIT 5
#define PIN_MOTOR_EN_PORT 'D'
#define PIN_MOTOR_EN_BIT 7
#define PIN_SERVO_PORT 'B'
#define PIN_SERVO_BIT 1
#define PIN_FORCE_ADC 0
#define PIN_ENC_MOTOR_A_PORT 'D'
#define PIN_ENC_MOTOR_A_BIT 2
#define PIN_ENC_MOTOR_B_PORT 'D'
#define PIN_ENC_MOTOR_B_BIT 3
#define PIN_ENC_ROTOR_A_PORT 'C'
#define PIN_ENC_ROTOR_A_BIT 1
#define PIN_ENC_ROTOR_B_PORT 'C'
#define PIN_ENC_ROTOR_B_BIT 2
#define PIN_LED_PORT 'B'
#define PIN_LED_BIT 5

/* Timer settings the plant needs to interpret the outputs. */
#define PWM_TOP 255             /* Timer0 8-bit fast PWM */
#define SERVO_TICKS_PER_US 2    /* Timer1 at 16 MHz / 8 */
#define SERVO_PERIOD_TICKS 40000u /* ICR1 + 1: 20 ms */
#define ADC_VREF_V 5.0f
#define ADC_COUNTS 1024

#endif
