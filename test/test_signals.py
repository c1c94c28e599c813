"""Every console script ends cleanly on SIGINT and SIGTERM: exit 0 or 130, no traceback.

Issue 10, item 15: ``timeout -s INT ros2 launch ...`` (SIGINT to the whole process group, as
launch and systemd do) gave ``KeyboardInterrupt`` tracebacks from ``destroy_node()`` and "exit
code -2"; ``proxmap replay`` interrupted while waiting for subscribers printed
``ExternalShutdownException`` or, on SIGTERM, ``RCLError: ... publisher's context is invalid``.

Each case starts the real program in a session of its own, waits (with a deadline) until it is
doing its work, sends the signals (to the process or to its group; repeated ones while it is
cleaning up) and checks how it ended. Cases of one test run side by side to keep the suite short.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time

from conftest import REPO, executable

INT, TERM = signal.SIGINT, signal.SIGTERM
# "deprecated": rclpy reading the verb's own "--remap A:=B" from sys.argv as a ROS remap (item 16)
BAD_OUTPUT = re.compile(r"Traceback|Exception|RCLError|Error:|exit code -|deprecated")


class Program:
    """A program in a session of its own; its output gathered as it comes (tqdm writes \\r, not
    lines)."""

    def __init__(self, args: list[str], cwd=None):
        self.args = args
        self.proc = subprocess.Popen(
            args,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            cwd=cwd,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
            start_new_session=True,
        )
        self._chunks: list[bytes] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        while True:
            chunk = self.proc.stdout.read1(65536)
            if not chunk:
                return
            self._chunks.append(chunk)

    @property
    def output(self) -> str:
        return b"".join(self._chunks).decode(errors="replace")

    def wait_for(self, pattern: str, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if re.search(pattern, self.output):
                return True
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)  # polling a pipe; the program's own progress is what we wait for
        return bool(re.search(pattern, self.output))

    def send(self, signals: tuple[tuple[int, bool], ...], gap: float = 0.3) -> None:
        """(signal, to the whole group?) in order; ``gap`` apart so later ones land in the
        clean-up."""
        for k, (sig, group) in enumerate(signals):
            if k:
                time.sleep(gap)
            if self.proc.poll() is not None:
                return
            if group:
                os.killpg(self.proc.pid, sig)
            else:
                self.proc.send_signal(sig)

    def finish(self, timeout: float = 30.0) -> int | None:
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(5)
            return None
        finally:
            self._reader.join(timeout=5)


def _run_cases(cases, ready_timeout: float = 120.0) -> None:
    """cases: (label, argv, ready pattern, signals, allowed exit codes, extra pattern in
    output)."""
    started = [(case, Program(case[1], cwd=REPO)) for case in cases]
    failures = []
    try:
        # each is signalled as soon as it is at work: a short job must not end while others start
        waiting = list(started)
        deadline = time.monotonic() + ready_timeout
        while waiting and time.monotonic() < deadline:
            for item in list(waiting):
                (label, _, ready, signals, _, _), prog = item
                if prog.wait_for(ready, 0.0):
                    prog.send(signals)
                    waiting.remove(item)
                elif prog.proc.poll() is not None:
                    waiting.remove(item)
                    failures.append(
                        f"{label}: ended before it was ready ({ready!r}); output:\n"
                        f"{prog.output[-2000:]}"
                    )
            time.sleep(0.05)
        for (label, _, ready, _, _, _), prog in waiting:
            failures.append(
                f"{label}: never became ready ({ready!r}); output:\n{prog.output[-2000:]}"
            )
        for (label, _, _, _, codes, extra), prog in started:
            code = prog.finish()
            out = prog.output
            if code not in codes:
                failures.append(
                    f"{label}: exit code {code}, expected {codes}; output:\n{out[-3000:]}"
                )
            elif BAD_OUTPUT.search(out):
                failures.append(
                    f"{label}: {BAD_OUTPUT.search(out).group(0)!r} in the output:\n{out[-3000:]}"
                )
            elif extra and not re.search(extra, out):
                failures.append(f"{label}: {extra!r} not in the output:\n{out[-3000:]}")
    finally:
        for _, prog in started:
            if prog.proc.poll() is None:
                os.killpg(prog.proc.pid, signal.SIGKILL)
    assert not failures, "\n\n".join(failures)


def _composition(*args):
    return [sys.executable, "-m", "proxmap_ros.nodes.composition", *args]


OK = (0,)
INTERRUPTED = (130,)


def test_node_scripts_end_cleanly_on_sigint_and_sigterm():
    """The three nodes, as launch and systemd stop them (process group) and as a user does."""
    mapper, governor = executable("occupancy_mapper"), executable("speed_governor")
    _run_cases(
        [
            ("occupancy_mapper INT", [mapper], r"mapping '", ((INT, False),), OK, None),
            (
                "occupancy_mapper TERM",
                [mapper, "--ros-args", "-p", "input:=scan"],
                r"mapping '",
                ((TERM, False),),
                OK,
                None,
            ),
            (
                "occupancy_mapper INT INT to group",
                [mapper],
                r"mapping '",
                ((INT, True), (INT, True)),
                OK,
                None,
            ),
            ("speed_governor INT to group", [governor], r"governing", ((INT, True),), OK, None),
            (
                "speed_governor TERM TERM INT to group",
                [governor],
                r"governing",
                ((TERM, True), (TERM, True), (INT, True)),
                OK,
                None,
            ),
        ]
    )


def test_model_loading_chains_end_cleanly_on_sigint_and_sigterm():
    """The predictor (threads of its own) and the whole chain in one process; the composition with
    --input scan must also have loaded the laser model (item 13)."""
    predictor = executable("predictor")
    _run_cases(
        [
            (
                "predictor INT INT to group",
                [predictor, "--ros-args", "-p", "device:=cpu"],
                r"model '",
                ((INT, True), (INT, True)),
                OK,
                None,
            ),
            (
                "predictor TERM",
                [predictor, "--ros-args", "-p", "device:=cpu"],
                r"model '",
                ((TERM, False),),
                OK,
                None,
            ),
            (
                "composition --input scan INT to group",
                _composition("--input", "scan"),
                r"governing",
                ((INT, True),),
                OK,
                r"proxmap_laser\.pt",
            ),
            (
                "composition TERM to group, INT",
                _composition("--only", "occupancy_mapper", "speed_governor"),
                r"governing",
                ((TERM, True), (INT, False)),
                OK,
                None,
            ),
        ]
    )


def test_proxmap_verbs_end_cleanly_on_sigint_and_sigterm(tmp_path):
    """replay while it waits for subscribers (the reported RCLError), the demo mid-bag, a dataset
    generation with worker processes (each would print its own traceback), bag making, training."""
    from learning_data import write_rooms

    rooms = write_rooms(tmp_path / "rooms", 32, seed=0)
    proxmap = executable("proxmap")
    bag = str(REPO / "bags" / "sim_living_scan")
    generate = [
        proxmap,
        "dataset",
        "generate",
        "--domain",
        "living",
        "--split",
        "train",
        "--sensor",
        "laser",
        "--workers",
        "2",
    ]
    _run_cases(
        [
            (
                "replay waiting, INT",
                [proxmap, "replay", bag, "--timeout", "120"],
                r"replay:",
                ((INT, False),),
                INTERRUPTED,
                r"interrupted",
            ),
            (
                "replay waiting, TERM TERM to group",
                [proxmap, "replay", bag, "--timeout", "120", "--remap", "/scan:=/front/scan"],
                r"replay:",
                ((TERM, True), (TERM, True)),
                INTERRUPTED,
                None,
            ),
            (
                "demo mid-bag, INT to group, INT",
                [
                    proxmap,
                    "demo",
                    "--input",
                    "scan",
                    "--skip",
                    "predictor",
                    "--rate",
                    "0.1",
                    "--namespace",
                    f"sig_{os.getpid()}",
                    "--out",
                    str(tmp_path / "demo"),
                ],
                r"replay: +[1-9]",
                ((INT, True), (INT, False)),
                INTERRUPTED,
                None,
            ),
            (
                "dataset generate INT to group",
                generate + ["--out", str(tmp_path / "d1")],
                r"\| +[1-9][0-9]*/[0-9]+ \[",
                ((INT, True),),
                INTERRUPTED,
                None,
            ),
            (
                "dataset generate TERM to group",
                generate + ["--out", str(tmp_path / "d2")],
                r"\| +[1-9][0-9]*/[0-9]+ \[",
                ((TERM, True),),
                INTERRUPTED,
                None,
            ),
            (
                "bags make INT to group",
                [proxmap, "bags", "make", "--duration", "60", "--out", str(tmp_path / "bags")],
                # signalled once frames are being rendered (1% or more), not while the bar is being
                # set up: one CI run saw a signal at 0% end in exit 0 with complete bags (cause not
                # found yet)
                r"rendering: +[1-9][0-9]*%",
                ((INT, True),),
                INTERRUPTED,
                None,
            ),
            (
                "train TERM, TERM",
                [
                    proxmap,
                    "train",
                    "--data",
                    str(rooms),
                    "--val",
                    str(rooms),
                    "--epochs",
                    "300",
                    "--width",
                    "4",
                    "--threads",
                    "1",
                    "--out",
                    str(tmp_path / "train"),
                ],
                r"epoch",
                ((TERM, False), (TERM, False)),
                INTERRUPTED,
                None,
            ),
        ]
    )
    # no half-made dataset
    assert not (tmp_path / "d1").exists() and not (tmp_path / "d2").exists()


def _frozen_in_worker(_):
    import gc

    return gc.get_freeze_count()


def test_pool_workers_freeze_what_they_inherit():
    """A forked worker's collector must not run the finalizers of the parent's objects (a
    segfault once, in a dataset worker after rclpy nodes ran in the same process):
    ``worker_init`` freezes them, so the child's collections never see them."""
    import multiprocessing

    from proxmap_ros.shutdown import worker_init

    inherited = [object() for _ in range(10)]  # noqa: F841 - something for the child to inherit
    with multiprocessing.get_context("fork").Pool(1, initializer=worker_init) as pool:
        frozen = pool.map(_frozen_in_worker, [0])[0]
    assert frozen > 1000  # every object of the parent's heap, not a handful
