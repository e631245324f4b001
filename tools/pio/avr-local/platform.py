"""avr-local: offline PlatformIO dev-platform for the ATmega328P.

The toolchain (avr-gcc, avr-size, avrdude) comes from the system PATH, so the
platform declares no packages and PlatformIO never needs its registry.
"""

from platformio.public import PlatformBase


class AvrlocalPlatform(PlatformBase):
    def is_embedded(self):
        # An uploader exists (system avrdude), even though no package declares it:
        # `pio test` then builds for the target and reads the target's output.
        return True
