"""SCons build script of the avr-local dev-platform.

Builds <build_dir>/<env>/firmware.elf and firmware.hex with the system avr-gcc,
reports flash/RAM use with avr-size (PlatformIO's `checkprogsize`, plus a
`size` target), and uploads with avrdude:

    avrdude -p m328p -c arduino -b 115200 -P $UPLOAD_PORT -D -U flash:w:firmware.hex:i

Board values (mcu, f_cpu, upload protocol/speed, memory sizes) come from
boards/<board>.json and can be overridden per env with board_* / upload_*.
"""

import os

from SCons.Script import (  # pylint: disable=import-error
    COMMAND_LINE_TARGETS,
    AlwaysBuild,
    Builder,
    Default,
    DefaultEnvironment,
)

env = DefaultEnvironment()
board = env.BoardConfig()


def avrdude_part(mcu):
    """avrdude's short part id: atmega328p -> m328p, attiny85 -> t85."""
    mcu = mcu.lower()
    for prefix, short in (("atmega", "m"), ("attiny", "t"), ("atxmega", "x")):
        if mcu.startswith(prefix):
            return short + mcu[len(prefix):]
    return mcu


env.Replace(
    PROGNAME="firmware",
    PROGSUFFIX=".elf",
    AR="avr-gcc-ar",
    AS="avr-gcc",
    CC="avr-gcc",
    CXX="avr-g++",
    GDB="avr-gdb",
    OBJCOPY="avr-objcopy",
    RANLIB="avr-gcc-ranlib",
    SIZETOOL="avr-size",
    ARFLAGS=["rc"],
    # sections counted by checkprogsize (avr-size -A prints "name size addr")
    SIZECHECKCMD="$SIZETOOL -A -d $SOURCES",
    SIZEPROGREGEXP=r"^(?:\.text|\.data|\.rodata|\.bootloader)\s+(\d+).*",
    SIZEDATAREGEXP=r"^(?:\.data|\.bss|\.noinit)\s+(\d+).*",
    SIZEPRINTCMD="$SIZETOOL -C --mcu=$BOARD_MCU $SOURCES",
    UPLOADER="avrdude",
    UPLOADERFLAGS=[
        "-p", avrdude_part(board.get("build.mcu", "atmega328p")),
        "-c", "$UPLOAD_PROTOCOL",
        "-b", "$UPLOAD_SPEED",
        "-P", '"$UPLOAD_PORT"',
        "-D",
    ],
    UPLOADCMD="$UPLOADER $UPLOADERFLAGS -U flash:w:$SOURCES:i",
)

env.Append(
    ASFLAGS=["-x", "assembler-with-cpp"],
    CCFLAGS=[
        "-Os",
        "-mmcu=$BOARD_MCU",
        "-ffunction-sections",
        "-fdata-sections",
    ],
    CPPDEFINES=[("F_CPU", "$BOARD_F_CPU")],
    LINKFLAGS=[
        "-Os",
        "-mmcu=$BOARD_MCU",
        "-Wl,--gc-sections",
    ],
    LIBS=["m"],
    BUILDERS=dict(
        ElfToHex=Builder(
            action=env.VerboseAction(
                "$OBJCOPY -O ihex -R .eeprom $SOURCES $TARGET", "Building $TARGET"
            ),
            suffix=".hex",
        ),
    ),
)

if "nobuild" in COMMAND_LINE_TARGETS:
    target_elf = os.path.join("$BUILD_DIR", "${PROGNAME}.elf")
    target_hex = os.path.join("$BUILD_DIR", "${PROGNAME}.hex")
else:
    target_elf = env.BuildProgram()
    target_hex = env.ElfToHex(os.path.join("$BUILD_DIR", "${PROGNAME}"), target_elf)
    env.Depends(target_hex, "checkprogsize")

AlwaysBuild(env.Alias("nobuild", target_hex))
target_buildprog = env.Alias("buildprog", target_hex, target_hex)

AlwaysBuild(
    env.Alias(
        "size",
        target_elf,
        env.VerboseAction("$SIZEPRINTCMD", "Calculating size $SOURCE"),
    )
)


def _before_upload(source, target, env):  # pylint: disable=unused-argument
    env.AutodetectUploadPort()


AlwaysBuild(
    env.Alias(
        "upload",
        target_hex,
        [
            env.VerboseAction(_before_upload, "Looking for upload port..."),
            env.VerboseAction("$UPLOADCMD", "Uploading $SOURCE"),
        ],
    )
)

Default([target_buildprog])
