"""Isolation: two graph runs at the same time on one machine give their one-at-a-time results.

Each run gets a ROS domain claimed with `isolation.claim_domain_id` and a probe in that
domain that captures the controller's torque commands. The runs differ (ζ = 0 vs 5 mm),
so a message crossing from one graph to the other would change a torque; each run must
equal, bit for bit, its own in-process reference (which a lone graph run equals, see
test_graph_lockstep.py).
"""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from bag_fixtures import SHORT_RUN
from rclpy.serialization import deserialize_message
from recording import run_values, servo_steps
from sensor_msgs.msg import JointState
from spinner import Spinner

from surface_following.graph import conversions, topics
from surface_following.graph.match_report import MatchReporter
from surface_following.graph.qos import LOCKSTEP
from surface_following.params import settings
from surface_following.params.overrides import parse_override
from surface_following.run import inprocess
from surface_following.run.bringup import executable
from surface_following.run.isolation import claim_domain_id

ZETAS_MM = (0.0, 5.0)
RUN_TIMEOUT_S = 300.0
PROBE_NAME = "isolation_probe"


class TorqueProbe:
    """Captures ``/surface_controller/joint_commands`` (serialised) in one ROS domain."""

    def __init__(self, domain_id: int) -> None:
        self._spinner = Spinner(domain_id)
        self.node = self._spinner.node(PROBE_NAME)
        self.payloads: list[bytes] = []
        self.node.create_subscription(
            JointState, topics.JOINT_COMMANDS, self.payloads.append, LOCKSTEP, raw=True
        )
        MatchReporter(self.node)  # bringup starts when the probe's reader matched

    def holds(self, stamp_ns: int) -> bool:
        """Whether the command stamped ``stamp_ns`` has arrived (the last few are looked at)."""
        return any(
            conversions.from_time(deserialize_message(data, JointState).header.stamp) == stamp_ns
            for data in self.payloads[-4:]
        )

    def close(self, last_stamp_ns: int | None, guard_s: float = 30.0) -> None:
        """Wait until the run's last command (``last_stamp_ns``; None: a failed run, no
        wait) arrived, then stop.

        ``guard_s`` is a failure guard: the controller is stopped without waiting for its
        readers' acknowledgements, so a last command lost in transit never comes.
        """
        deadline = time.monotonic() + guard_s
        while last_stamp_ns is not None and not self.holds(last_stamp_ns):
            if time.monotonic() > deadline:
                break
            time.sleep(0.02)
        self._spinner.close()

    def torques(self) -> tuple[np.ndarray, np.ndarray]:
        """First command per stamp (a retransmitted step repeats it): stamps [ns], τ [N·m]."""
        messages = [deserialize_message(data, JointState) for data in self.payloads]
        stamps = np.array([conversions.from_time(m.header.stamp) for m in messages])
        torques = np.array([list(m.effort) for m in messages])
        unique, first = np.unique(stamps, return_index=True)
        return unique, torques[first]


def overrides(zeta_mm: float) -> list[str]:
    return [*SHORT_RUN, f"zeta_mm:={zeta_mm!r}"]


def bringup_command(domain_id: int, log_dir: Path, zeta_mm: float) -> list[str]:
    command = [str(executable("bringup")), "--domain-id", str(domain_id)]
    command += ["--log-dir", str(log_dir), "--wait-subscriber", topics.JOINT_COMMANDS]
    command += ["--wait-ready", PROBE_NAME]
    for override in overrides(zeta_mm):
        command += ["-p", override]
    return command


def last_stamp_ns(zeta_mm: float) -> int:
    """Stamp of the run's last servo step [ns]."""
    values = run_values(overrides(zeta_mm))
    return (servo_steps(overrides(zeta_mm)) - 1) * settings.timing(values).servo_period_ns


def reference(zeta_mm: float) -> dict[str, np.ndarray]:
    values = inprocess.values_from_params_file(
        inprocess.default_params_file(), dict(map(parse_override, overrides(zeta_mm)))
    )
    return inprocess.run(values).arrays()


@pytest.fixture(scope="module")
def concurrent_runs(tmp_path_factory) -> dict:
    """Both graph runs started together; their torques, domains, outputs and wall time."""
    domains = [claim_domain_id(set_environment=False) for _ in ZETAS_MM]
    probes = [TorqueProbe(domain) for domain in domains]
    processes = []
    started = time.monotonic()
    try:
        for domain, zeta_mm in zip(domains, ZETAS_MM, strict=True):
            log_dir = tmp_path_factory.mktemp(f"zeta_{zeta_mm:g}mm".replace(".", "p"))
            processes.append(
                subprocess.Popen(
                    bringup_command(domain, log_dir, zeta_mm),
                    stdout=subprocess.PIPE,
                    stderr=subprocess.STDOUT,
                    text=True,
                )
            )
        outputs = [process.communicate(timeout=RUN_TIMEOUT_S)[0] for process in processes]
        wall_s = time.monotonic() - started
    finally:
        for process in processes:
            if process.poll() is None:
                process.kill()
                process.wait()
        for k, (probe, zeta_mm) in enumerate(zip(probes, ZETAS_MM, strict=True)):
            completed = k < len(processes) and processes[k].returncode == 0
            probe.close(last_stamp_ns(zeta_mm) if completed else None)
    print(f"\ntwo concurrent graph runs took {wall_s:.1f} s of wall time")
    return {
        "domains": domains,
        "codes": [process.returncode for process in processes],
        "outputs": outputs,
        "torques": [probe.torques() for probe in probes],
        "wall_s": wall_s,
    }


def test_concurrent_runs_use_different_domains_and_both_complete(concurrent_runs) -> None:
    first, second = concurrent_runs["domains"]
    assert first != second
    for code, output in zip(concurrent_runs["codes"], concurrent_runs["outputs"], strict=True):
        assert code == 0, output
        assert "bringup: run complete" in output


def test_concurrent_runs_each_equal_their_own_in_process_reference(concurrent_runs) -> None:
    references = [reference(zeta_mm) for zeta_mm in ZETAS_MM]
    # The cases part at the first contact; from there a message from the other graph shows.
    steps = min(len(r["tau_nm"]) for r in references)
    differ = np.flatnonzero(
        np.any(references[0]["tau_nm"][:steps] != references[1]["tau_nm"][:steps], axis=1)
    )
    assert differ.size > 0
    for (stamps, torques), expected in zip(concurrent_runs["torques"], references, strict=True):
        # The probe's subscription may match the controller's publisher a few steps after the
        # start (volatile QoS); it must hold every step from its first one to the end.
        offset = int(np.searchsorted(expected["stamp_ns"], stamps[0]))
        assert offset < differ[0], "the capture starts after the runs part"
        end = offset + len(stamps)
        assert end >= len(expected["stamp_ns"]) - 1  # the probe may miss the very last
        np.testing.assert_array_equal(stamps, expected["stamp_ns"][offset:end])
        np.testing.assert_array_equal(torques, expected["tau_nm"][offset:end])
