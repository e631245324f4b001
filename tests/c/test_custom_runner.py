"""PlatformIO custom test runner for `test_framework = custom` (unity_lite).

Used by every env of platformio.ini. It

* adds tests/c/unity_lite to the test build (include path + unity.c), so with
  `test_framework = unity` the real Unity is used instead and unity_lite is out
  of the picture;
* parses the program's output, one line per test (Unity's format):
      <file>:<line>:<name>:PASS
      <file>:<line>:<name>:FAIL: <message>
      <file>:<line>:<name>:IGNORE[: <message>]
  and the closing line "N passed, N failed" (", N skipped" may follow);
* fails the suite on any FAIL line, on a missing or inconsistent summary line,
  and on a nonzero exit status of the program / of the simulator runner;
* for an embedded env with `test_testing_command` (simulated target), skips
  the upload stage: the command runs the firmware itself.
"""

import os
import re
import signal

import click

from platformio.public import TestCase, TestCaseSource, TestRunnerBase, TestStatus
from platformio.test.exception import UnitTestError, UnitTestSuiteError
from platformio.test.runners.readers.native import NativeTestOutputReader
from platformio.test.runners.readers.serial import SerialTestOutputReader

UNITY_LITE_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "unity_lite")

CASE_RE = re.compile(
    r"^(?P<file>[^:\s][^:]*):(?P<line>\d+):(?P<name>[^:]+):"
    r"(?P<status>PASS|FAIL|IGNORE)(?::\s?(?P<message>.*))?$"
)
SUMMARY_RE = re.compile(
    r"^(?:\w+:\s*)?(?P<passed>\d+) passed, (?P<failed>\d+) failed"
    r"(?:, (?P<skipped>\d+) skipped)?$"
)
# lines worth showing even without -v (simulator runner diagnostics, INFO)
ECHO_RE = re.compile(r"^(simavr(_run)?: |stack: |cycles: \d+$)|^[^:\s][^:]*:\d+:[^:]+:INFO:")

SIM_EXIT = {2: "timeout (max cycles)", 3: "crash"}


class _ProgramReader(NativeTestOutputReader):
    """Runs the program (or test_testing_command); clearer exit messages."""

    def __init__(self, test_runner, simulated):
        super().__init__(test_runner)
        self.simulated = simulated

    def raise_for_status(self, return_code):  # pylint: disable=arguments-differ
        if return_code < 0:
            try:
                name = signal.Signals(-return_code).name
            except ValueError:
                name = str(-return_code)
            raise UnitTestError(f"Program was killed by signal {name}")
        if return_code == 124:
            raise UnitTestError("Program timed out (status 124 from `timeout`)")
        if self.simulated:
            what = SIM_EXIT.get(return_code, "error")
            raise UnitTestError(f"Simulator runner exited with status {return_code}: {what}")
        raise UnitTestError(f"Program exited with status {return_code}")


class CustomTestRunner(TestRunnerBase):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._summary = None
        self._counts = {TestStatus.PASSED: 0, TestStatus.FAILED: 0, TestStatus.SKIPPED: 0}

    def _env_option(self, name, default=None):
        return self.project_config.get(f"env:{self.test_suite.env_name}", name, default)

    # ---- build ---------------------------------------------------------------
    def configure_build_env(self, env):
        env.Prepend(CPPPATH=[UNITY_LITE_DIR])
        env.BuildSources(os.path.join("$BUILD_DIR", "unity_lite"), UNITY_LITE_DIR)
        return env

    # ---- stages ----------------------------------------------------------------
    def setup(self):
        if self.platform.is_embedded() and self._env_option("test_testing_command"):
            # simulated target: build only, the testing command runs the ELF
            self.options.without_uploading = True

    def stage_testing(self):
        if self.options.without_testing:
            return None
        click.secho("Testing...", bold=True)
        command = self._env_option("test_testing_command")
        test_port = self.get_test_port()
        if command or not self.platform.is_embedded() and (not test_port or "://" not in test_port):
            simulated = bool(command) and self.platform.is_embedded()
            _ProgramReader(self, simulated).begin()
        else:
            SerialTestOutputReader(self).begin()
        self._check_summary()
        return None

    def _check_summary(self):
        if self._summary is None:
            raise UnitTestSuiteError(
                "No summary line 'N passed, N failed' in the test output: the program "
                "stopped early (crash, reset, hang) or did not call UNITY_END()"
            )
        passed, failed, skipped = self._summary
        seen = self._counts
        if (passed, failed, skipped) != (
            seen[TestStatus.PASSED],
            seen[TestStatus.FAILED],
            seen[TestStatus.SKIPPED],
        ):
            raise UnitTestSuiteError(
                f"Summary says {passed} passed, {failed} failed, {skipped} skipped, but the "
                f"output has {seen[TestStatus.PASSED]} PASS, {seen[TestStatus.FAILED]} FAIL "
                f"and {seen[TestStatus.SKIPPED]} IGNORE lines"
            )

    # ---- output parsing ------------------------------------------------------------
    def on_testing_line_output(self, line):
        if self.options.verbose:
            click.echo(line, nl=False)
        text = line.strip()
        if not text:
            return
        match = CASE_RE.match(text)
        if match:
            status = {
                "PASS": TestStatus.PASSED,
                "FAIL": TestStatus.FAILED,
                "IGNORE": TestStatus.SKIPPED,
            }[match.group("status")]
            case = TestCase(
                name=match.group("name").strip(),
                status=status,
                message=(match.group("message") or "").strip() or None,
                stdout=text,
                source=TestCaseSource(
                    filename=match.group("file"), line=int(match.group("line"))
                ),
            )
            self._counts[status] += 1
            self.test_suite.add_case(case)
            if not self.options.verbose:
                click.echo(case.humanize())
            return
        match = SUMMARY_RE.match(text)
        if match:
            self._summary = (
                int(match.group("passed")),
                int(match.group("failed")),
                int(match.group("skipped") or 0),
            )
            if not self.options.verbose:
                click.echo(text)
            # a board keeps running after the summary: stop reading it
            self.test_suite.on_finish()
            return
        if not self.options.verbose and ECHO_RE.match(text):
            click.echo(text)
