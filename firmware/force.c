#include "force.h"

#include <avr/io.h>

#include "pins.h"

static uint16_t last;

void force_init(void)
{
    ADMUX = (uint8_t)((1u << REFS0) | PIN_FORCE_ADC); /* AVcc */
    DIDR0 = (uint8_t)(1u << PIN_FORCE_ADC);
    ADCSRA = (uint8_t)((1u << ADEN) | (1u << ADSC) | (1u << ADPS2) | (1u << ADPS1) | (1u << ADPS0));
}

uint16_t force_sample(void)
{
    if (!(ADCSRA & (1u << ADSC))) {
        last = ADC;
        ADCSRA |= (uint8_t)(1u << ADSC);
    }
    return last;
}
