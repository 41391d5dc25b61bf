"""The transport benchmark's traffic model: the real graph's per-step messages, as flows.

:data:`FLOWS` is built from the graph's contract (``graph/contract.py``): one flow per
topic, its named rate resolved into messages per step with the rates of config/paper.yaml.
:data:`LEVERS` are variants of that traffic with fewer messages per step.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

from surface_following.graph import contract, topics
from surface_following.graph.lockstep import LockstepTiming

ARM_SIM = contract.ARM_SIM
FT_SENSOR = contract.FT_SENSOR
PHASE_SUPERVISOR = contract.PHASE_SUPERVISOR
SURFACE_CONTROLLER = contract.SURFACE_CONTROLLER
WORKER_NAMES = contract.NODES
SIM_TIME_NODES = contract.SIM_TIME_NODES

# The rates of config/paper.yaml [Hz].
SERVO_RATE_HZ = 1000.0
FT_RATE_HZ = 3000.0
TEMPERATURE_RATE_HZ = 10.0
CLOCK_RATE_HZ = 100.0
TIMING = LockstepTiming.from_rates(SERVO_RATE_HZ, FT_RATE_HZ, TEMPERATURE_RATE_HZ)
FT_PER_STEP = TIMING.ft_per_servo
TEMPERATURE_EVERY_STEPS = TIMING.temperature_period_ns // TIMING.servo_period_ns
CLOCK_EVERY_STEPS = round(SERVO_RATE_HZ / CLOCK_RATE_HZ)


@dataclass(frozen=True)
class Flow:
    """One topic's traffic in servo step ``k`` of a run of ``N`` steps (``last = N − 1``).

    ``per_step`` messages on the steps with ``k % every_steps == 0`` (and on the last step
    if ``also_last``); ``every_steps = 0``: ``per_step`` messages once, at start-up.
    ``step_0`` overrides the count of step 0. With ``sample_stamps`` the ``i``-th of the
    ``n`` messages of step ``k ≥ 1`` is stamped ``⌊((k−1)·n + i)·T/n⌋`` (F/T samples),
    else every message is stamped ``t_k``. ``subscribers``: the workers that subscribe
    (for ``/clock``: rclpy's time source of the ``use_sim_time`` nodes).
    """

    publisher: str
    topic: str
    per_step: int
    subscribers: tuple[str, ...] = ()
    every_steps: int = 1
    also_last: bool = False
    step_0: int | None = None
    sample_stamps: bool = False

    def count_at(self, k: int, last: int) -> int:
        """Messages published with step ``k`` (0 for start-up-only flows)."""
        if self.every_steps == 0:
            return 0
        if k == 0 and self.step_0 is not None:
            return self.step_0
        if k % self.every_steps == 0 or (self.also_last and k == last):
            return self.per_step
        return 0

    def total(self, cycles: int) -> int:
        """Messages published in a run of ``cycles`` steps."""
        if self.every_steps == 0:
            return self.per_step
        return sum(self.count_at(k, cycles - 1) for k in range(cycles))

    def stamps(self, k: int, last: int, period_ns: int = TIMING.servo_period_ns) -> list[int]:
        """Stamps [ns] of the messages published with step ``k``, in publication order."""
        n = self.count_at(k, last)
        if self.sample_stamps and k >= 1:
            return [((k - 1) * n + i) * period_ns // n for i in range(1, n + 1)]
        return [k * period_ns] * n


def resolve_rates(timing: LockstepTiming, clock_every_steps: int) -> dict[str, tuple[int, int]]:
    """Named rate of the contract → (messages on a due step, due every n steps; 0: once).

    ``servo``: one per step; ``ft``: ``ft_per_servo`` per step; ``temperature`` and
    ``clock``: one every their period in steps; ``change``: one at start-up (a run
    changes them a few times only).
    """
    return {
        "servo": (1, 1),
        "ft": (timing.ft_per_servo, 1),
        "temperature": (1, timing.temperature_period_ns // timing.servo_period_ns),
        "clock": (1, clock_every_steps),
        "change": (1, 0),
    }


def contract_flows(
    timing: LockstepTiming = TIMING, clock_every_steps: int = CLOCK_EVERY_STEPS
) -> tuple[Flow, ...]:
    """One flow per topic of ``contract.TOPICS``, in the contract's (publication) order."""
    rates = resolve_rates(timing, clock_every_steps)
    flows = []
    for topic in contract.TOPICS:
        per_step, every_steps = rates[topic.rate]
        flows.append(
            Flow(
                topic.publisher,
                topic.name,
                per_step,
                topic.subscribers,
                every_steps=every_steps,
                also_last=topic.also_last,
                step_0=topic.first_step,
                sample_stamps=topic.sample_stamps,
            )
        )
    return tuple(flows)


# The real graph's per-step traffic, in each publisher's publication order.
FLOWS: tuple[Flow, ...] = contract_flows()


@dataclass(frozen=True)
class Lever:
    """A variant of the per-step traffic with fewer messages and the same content.

    ``merge``: topics sent as one message, carried by the first topic's flow (the others
    are dropped). ``batch``: sample-stamped flows whose samples of a step travel as one
    message, stamped with the step's last sample (what the lockstep gates on).
    """

    description: str
    merge: tuple[str, ...] = ()
    batch: tuple[str, ...] = ()


# Measured against FLOWS to choose the next change to the real graph by numbers.
LEVERS: dict[str, Lever] = {
    "merge_controller_plots": Lever(
        "surface_controller's 4 plot topics as 1 message per step",
        merge=(topics.TRACKING_ERROR, topics.DESIRED_TIP, topics.BETA_HAT, topics.NORMAL),
    ),
    "merge_ground_truth": Lever(
        "arm_sim's true contact wrench and tip as 1 message per step",
        merge=(topics.TRUE_CONTACT, topics.TRUE_TIP),
    ),
    "batch_ft": Lever(
        "the 3 F/T samples of a step as 1 message, raw and filtered",
        batch=(topics.FT_RAW, topics.FT_WRENCH),
    ),
}


def lever_flows(levers: Sequence[str] = ()) -> tuple[Flow, ...]:
    """:data:`FLOWS` with the named :data:`LEVERS` applied (ValueError for unknown names)."""
    unknown = [name for name in levers if name not in LEVERS]
    if unknown:
        raise ValueError(f"lever {unknown[0]!r} is not one of {sorted(LEVERS)}")
    dropped = {t for name in levers for t in LEVERS[name].merge[1:]}
    batched = {t for name in levers for t in LEVERS[name].batch}
    return tuple(
        replace(flow, per_step=1) if flow.topic in batched else flow
        for flow in FLOWS
        if flow.topic not in dropped
    )


def messages_per_step(cycles: int, flows: Sequence[Flow] = FLOWS) -> float:
    """Messages published per servo step, averaged over a run of ``cycles`` steps."""
    return sum(flow.total(cycles) for flow in flows) / cycles


def flows_of(publisher: str, flows: Sequence[Flow] = FLOWS) -> tuple[Flow, ...]:
    """The flows ``publisher`` publishes, in publication order."""
    return tuple(flow for flow in flows if flow.publisher == publisher)


def expected_counts(cycles: int, flows: Sequence[Flow] = FLOWS) -> dict[str, int]:
    """Messages per topic the graph publishes in a run of ``cycles`` steps."""
    return {flow.topic: flow.total(cycles) for flow in flows}


def expected_matches(
    recorder: bool = False, flows: Sequence[Flow] = FLOWS
) -> dict[str, tuple[int, int]]:
    """``topic -> (publishers, subscribers)`` to be matched before the run starts.

    Every flow with a subscriber; with ``recorder`` every topic gets one subscriber more.
    """
    expected = {}
    for flow in flows:
        subscribers = len(flow.subscribers) + int(recorder)
        if subscribers:
            expected[flow.topic] = (1, subscribers)
    return expected
