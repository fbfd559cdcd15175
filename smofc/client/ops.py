"""Each request of the client written once, as a generator the two clients drive.

An operation yields :class:`Wait` (a condition on the view and a deadline) whenever it
must wait for the bus, and is sent back whether the condition came true. The blocking
:class:`~smofc.client.sync.Client` drives it with a condition variable, the
:class:`~smofc.client.aio.AsyncClient` with an asyncio event: the logic (what to send,
what to wait for, what is an error) is the same code for both.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable, Generator, Mapping, TypeVar

from smofc.client import requests as rq
from smofc.client.errors import BadParameter, ClientTimeout, NoAnswer, Refused
from smofc.client.model import AxisStatus, NodeInfo
from smofc.client.session import Session

T = TypeVar("T")


@dataclass(frozen=True)
class Wait:
    """Until ``pred()`` (called with the view locked) or the monotonic ``deadline``."""

    pred: Callable[[], bool]
    deadline: float


Op = Generator[Wait, bool, T]

#: how long the client listens after it opens the bus before it judges who is there:
#: the heartbeats come at 10 Hz, so every node has sent at least three, s
LISTEN_S = 0.35
#: a diagnostic frame (10 Hz) must come within this long of a request, s; a loaded host
#: may delay a node by more than a period (CI saw a drive answer late at 2.5 periods)
CONFIRM_S = 1.0


def _never() -> bool:
    return False


def listen(s: Session, seconds: float) -> Op[None]:
    """Until the bus has been listened to for ``seconds`` since it was opened."""
    until = s.started + seconds
    if time.monotonic() < until:
        yield Wait(_never, until)


def discover(s: Session, timeout: float) -> Op[list[NodeInfo]]:
    yield from listen(s, timeout)
    with s.cond:
        return s.view.nodes(time.monotonic())


def status(s: Session, node: int | None, listen_s: float,
           max_age: float | None = None) -> Op[dict[int, AxisStatus]]:
    what = rq.call("status", node=node)
    node = rq.node_arg(what, node)
    if node is not None:
        def both() -> bool:
            return node in s.view.last and {"CTRL_HEARTBEAT", "DRIVE_HEARTBEAT"} <= s.view.last[node].keys()
        # both heartbeats of that node, or whatever came within listen_s
        if not (yield Wait(both, max(s.started + listen_s, time.monotonic()))):
            yield from listen(s, listen_s)
    else:
        yield from listen(s, listen_s)
    with s.cond:
        now = time.monotonic()
        heard = s.view.axes(now, max_age)
        nodes = [node] if node is not None else heard
        if not nodes or nodes[0] not in heard:
            within = f"{max_age:g}" if max_age is not None else f"{listen_s:g}"
            raise NoAnswer(f"{what}: {'nothing heard from node %d' % node if node else 'no node heard'} on the bus "
                           f"within {within} s")
        return {n: s.view.status(n, now, max_age) for n in nodes}


def resolve(s: Session, what: str, role: str, node: int | None) -> Op[int]:
    """``node``, or the one node of ``role`` on the bus when it is None (several: an error,
    never a guess: a fault must not land on the wrong axis)."""
    node = rq.node_arg(what, node)
    if node is not None:
        return node
    now = time.monotonic()

    def one() -> bool:
        return bool(s.view.nodes(time.monotonic(), role))
    yield Wait(one, max(now + LISTEN_S, s.started + LISTEN_S))
    yield from listen(s, LISTEN_S)
    with s.cond:
        found = sorted({n.node for n in s.view.nodes(time.monotonic(), role)})
    if not found:
        raise NoAnswer(f"{what}: no {role} heard on the bus within {LISTEN_S:g} s")
    if len(found) > 1:
        raise BadParameter(f"{what}: node: several {role}s on the bus ({', '.join(map(str, found))}): name one")
    return found[0]


def _count(s: Session, node: int, message: str) -> int:
    c = s.view.count.get(node)
    return c[message] if c is not None else 0


def _confirmed(s: Session, what: str, node: int, message: str, field: str, role: str, frames: list[Any],
               refusal: str) -> Op[None]:
    """Send ``frames`` and judge them by the node's ``message`` (a 10 Hz diagnostic):
    its ``field`` moved between the frame before and the second after (the first may
    have left before our frames arrived) -> :class:`Refused`."""
    base = _count(s, node, message)
    if not (yield Wait(lambda: _count(s, node, message) > base, time.monotonic() + CONFIRM_S)):
        raise NoAnswer(f"{what}: no {role} of node {node} answered on the bus (no {message} within {CONFIRM_S:g} s)")
    with s.cond:
        before = s.view.last[node][message][field]
        base = _count(s, node, message)
    s.send(frames)
    if not (yield Wait(lambda: _count(s, node, message) >= base + 2, time.monotonic() + 2 * CONFIRM_S)):
        raise NoAnswer(f"{what}: sent, but no {role} of node {node} answered to confirm (no {message})")
    with s.cond:
        after = s.view.last[node][message][field]
    s.unconfirmed = False  # the node has answered since: our frames were on its queue before
    if after != before:
        raise Refused(f"{what}: refused by the {role} ({refusal})")


#: what confirms a request to each role: its diagnostic frame, the counter of refusals, and why
CONFIRM = {"controller": ("CTRL_DIAG", "refused", "accept_remote_reference is false in its config"),
           "drive": ("DRIVE_DIAG", "refused_inject", "allow_fault_injection is false in its config")}


def _request(s: Session, what: str, role: str, node: int | None, build: Callable[[int], list[Any]],
             confirm: bool) -> Op[int]:
    """Frames ``build(node)`` to one node of ``role``: checked first (built for node 1, before
    anyone is asked), the node resolved, sent, and with ``confirm`` judged by its diagnostics."""
    build(1)
    n = yield from resolve(s, what, role, node)
    frames = build(n)
    if confirm:
        message, field, refusal = CONFIRM[role]
        yield from _confirmed(s, what, n, message, field, role, frames, refusal)
    else:
        s.send(frames)
    return n


def set_speed(s: Session, rpm: float, profile: str, node: int | None, confirm: bool,
              params: Mapping[str, float]) -> Op[int]:
    what = rq.call("set_speed", rpm, profile=profile, node=node)
    return (yield from _request(s, what, "controller", node,
                                lambda n: rq.speed_frames(s.codec, what, n, rpm, profile, dict(params)), confirm))


def inject(s: Session, kind: str, node: int | None, at: float, confirm: bool,
           params: Mapping[str, float]) -> Op[int]:
    what = rq.call("inject", kind, node=node)
    return (yield from _request(s, what, "drive", node,
                                lambda n: rq.inject_frames(s.codec, what, n, kind, at, dict(params))[0], confirm))


def command(s: Session, name: str, target: str, node: int | None) -> Op[None]:
    what = rq.call(name, target=target, node=node)
    node = rq.node_arg(what, node)
    s.send([rq.command_frame(s.codec, what, name, target, node)])
    return
    yield  # a generator like the others: nothing to wait for


def wait_for(s: Session, predicate: Callable[[dict[int, AxisStatus]], bool], timeout: float) -> Op[
        dict[int, AxisStatus]]:
    what = f"wait_for({getattr(predicate, '__name__', 'predicate')}, timeout={timeout:g})"
    box: list[dict[int, AxisStatus]] = []

    def ok() -> bool:
        axes = {n: s.view.status(n) for n in s.view.axes()}
        if axes and predicate(axes):
            box.append(axes)
            return True
        return False
    if not (yield Wait(ok, time.monotonic() + timeout)):
        raise ClientTimeout(f"{what}: not true within {timeout:g} s")
    return box[0]


def run(s: Session, op: Op[T]) -> T:
    """Drive ``op`` blocking (the :class:`~smofc.client.sync.Client`)."""
    try:
        w = next(op)
        while True:
            w = op.send(s.wait(w.pred, w.deadline))
    except StopIteration as stop:
        return stop.value  # type: ignore[no-any-return]
