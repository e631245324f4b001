"""native-local: offline PlatformIO dev-platform for host programs (system gcc)."""

from platformio.public import PlatformBase


class NativelocalPlatform(PlatformBase):
    # Not embedded: `pio test` runs the built program on the host.
    def is_embedded(self):
        return False
