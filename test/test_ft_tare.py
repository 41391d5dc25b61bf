"""ft_sensor's ``~/tare`` service on the real graph: accepted while free, refused in contact.

One short run (bringup, with the probe of ``graph_probe`` capturing every topic). The test
process calls ``/ft_sensor/tare`` at two moments chosen by the supervisor's statuses as
they arrive (``graph_kill.wait_for_event``): in free motion after the start tare, and in
CONSTRAINED. A service call halts nothing, so the lockstep goes on meanwhile; the
responses, the node's log and the completed run are checked afterwards.

The short run's rest at C is lengthened to the paper's 0.5 s (``rest_s:=0.5``): the arm
holds still for 0.4 s after the 0.1 s start tare, so the call and the re-tare's 0.1 s of
samples both fall in that still stretch, long before the first contact.
"""

from __future__ import annotations

import re
import subprocess
import threading
from pathlib import Path

from graph_kill import StatusView, statuses, stop_process, wait_for_event
from graph_probe import GraphProbe, graph_command, run_end
from spinner import Spinner
from std_srvs.srv import Trigger

from surface_following.params.presets import SHORT_RUN

TARE_SERVICE = "/ft_sensor/tare"
OVERRIDES = [*SHORT_RUN, "rest_s:=0.5"]
MS = 1_000_000
# config/paper.yaml: tare_samples 300 at ft_rate_hz 3000, so a tare lasts 0.1 s and the
# start tare ends at 0.1 s
TARE_NS = 100 * MS
FREE_CALL_NS = 150 * MS  # call once the start tare is done, still at rest
# CONSTRAINED for this long before the call, so that ft_sensor has the phase message
# (published after the status that first says CONSTRAINED)
CONTACT_HELD_NS = 20 * MS
# failure guards only
SERVICE_GUARD_S = 60.0
EVENT_GUARD_S = 240.0
CALL_GUARD_S = 30.0
RUN_GUARD_S = 300.0


class ConstrainedFor:
    """Fires on the first status at least ``held_ns`` after the first CONSTRAINED one."""

    def __init__(self, held_ns: int) -> None:
        self.held_ns = held_ns
        self.since_ns: int | None = None

    def __call__(self, status: StatusView) -> bool:
        if status.phase != "CONSTRAINED":
            self.since_ns = None
            return False
        if self.since_ns is None:
            self.since_ns = status.stamp_ns
        return status.stamp_ns - self.since_ns >= self.held_ns


def call(client, guard_s: float = CALL_GUARD_S) -> Trigger.Response:
    """One Trigger call, answered while the caller's spinner thread spins."""
    done = threading.Event()
    future = client.call_async(Trigger.Request())
    future.add_done_callback(lambda _future: done.set())
    assert done.wait(guard_s), f"{TARE_SERVICE} did not answer in {guard_s} s"
    return future.result()


def test_tare_is_accepted_while_free_refused_in_contact_and_the_run_completes(
    tmp_path: Path,
) -> None:
    probe = GraphProbe()
    spinner = Spinner()
    client = spinner.node("tare_caller").create_client(Trigger, TARE_SERVICE)
    command = graph_command(OVERRIDES, bringup_args=["--log-dir", str(tmp_path)])
    bringup = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    try:
        assert client.wait_for_service(timeout_sec=SERVICE_GUARD_S), "no tare service"
        free = wait_for_event(
            probe.capture,
            lambda s: s.phase == "FREE" and s.stamp_ns >= FREE_CALL_NS,
            bringup,
            EVENT_GUARD_S,
        )
        accepted = call(client)
        constrained = wait_for_event(
            probe.capture, ConstrainedFor(CONTACT_HELD_NS), bringup, EVENT_GUARD_S
        )
        refused = call(client)
        output, _ = bringup.communicate(timeout=RUN_GUARD_S)
        ended = probe.wait_for_end()
    finally:
        stop_process(bringup)
        spinner.close()
        probe.close()

    assert bringup.returncode == 0, output
    assert ended, "the probe did not receive the run's end"
    assert run_end(probe.capture.payloads)[0] == "done"
    assert free.segment == "REST"  # the call came with the arm at rest
    assert accepted.success is True, accepted.message
    assert accepted.message == "re-taring from the next 300 samples (0.1 s)"
    assert refused.success is False
    assert "CONSTRAINED" in refused.message
    assert constrained.phase == "CONSTRAINED"
    phases = probe.capture.phases()
    assert "CONSTRAINED" in phases
    assert phases[-1] == "FREE"

    # the re-tare ran to its end in free motion: 300 samples after the call's status,
    # before the first contact; and nothing cancelled it
    log = (tmp_path / "ft_sensor.log").read_text(errors="replace")
    done = re.findall(r"re-tare done at sample (\d+) ns", log)
    assert len(done) == 1, log[-3000:]
    done_ns = int(done[0])
    first_contact_ns = min(s.stamp_ns for s in statuses(probe.capture) if s.phase != "FREE")
    assert free.stamp_ns + TARE_NS - MS <= done_ns < first_contact_ns  # 1 ms: stamp rounding
    assert "re-tare cancelled" not in log
