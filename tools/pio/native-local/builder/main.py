"""SCons build script of the native-local dev-platform.

Builds <build_dir>/<env>/program with the host's gcc (override with the CC
environment variable). There is no upload: `pio test` runs the program on the
host and `pio run -t exec` runs it too.
"""

import os

from SCons.Script import (  # pylint: disable=import-error
    COMMAND_LINE_TARGETS,
    AlwaysBuild,
    Default,
    DefaultEnvironment,
)

env = DefaultEnvironment()

env.Replace(
    AR=os.environ.get("AR", "ar"),
    AS=os.environ.get("CC", "gcc"),
    CC=os.environ.get("CC", "gcc"),
    CXX=os.environ.get("CXX", "g++"),
    RANLIB=os.environ.get("RANLIB", "ranlib"),
    ARFLAGS=["rc"],
    PROGNAME="program",
    PROGSUFFIX="",
)

if "nobuild" in COMMAND_LINE_TARGETS:
    target_bin = os.path.join("$BUILD_DIR", "${PROGNAME}${PROGSUFFIX}")
else:
    target_bin = env.BuildProgram()

AlwaysBuild(env.Alias("nobuild", target_bin))
target_buildprog = env.Alias("buildprog", target_bin, target_bin)

AlwaysBuild(
    env.Alias(
        ["exec", "upload"],
        target_bin,
        env.VerboseAction("$SOURCE $PROGRAM_ARGS", "Running $SOURCE"),
    )
)

Default([target_buildprog])
