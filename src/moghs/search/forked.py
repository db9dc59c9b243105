"""Run pure functions of the driver's state in forked copies of the driver.

Why fork: a batched design phase reads a design space and a design DAG of millions of
states (gigabytes in a long run). Sending them to worker processes would cost more than
the work; a forked child has them at once, copy-on-write, as they are at the moment
of the fork. Each child therefore sees the same state, whatever ran before it in another
child, which is what makes the results independent of how many children there are.

A child must not touch what it shares with its parent beyond memory: no open database,
no Ray calls, no threads it did not start. It computes, sends its results back through a
pipe (our own objects between our own processes, never a file a user received) and leaves
with ``os._exit``. Torch is limited to one thread in a child: its OpenMP pool does not
survive a fork, and the parent's other cores belong to the other children.

A child must also end with its parent. A fork copies every descriptor, including the
receiving ends of its own pipe and of its running siblings' pipes; a child of a killed
driver would then block for ever writing a large result into a pipe that it itself keeps
open, holding its copy of the driver's memory. So a child first closes the receiving ends
it inherited, and on Linux asks to be killed when its parent dies (``PR_SET_PDEATHSIG``).
"""

from __future__ import annotations

import multiprocessing
from multiprocessing import connection as mp_connection
import os
import signal
import sys
import traceback
from typing import Callable, Sequence, TypeVar

from moghs.errors import MoghsError

T = TypeVar("T")
R = TypeVar("R")


class ForkError(MoghsError, RuntimeError):
    """A forked child failed or died before it sent its results."""


_PR_SET_PDEATHSIG = 1


def _die_with(parent: int) -> None:
    """Ask Linux to SIGKILL this process when its parent dies (elsewhere: the closed pipes
    make a write fail instead, once the orphan has computed its result)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # the parent died before the request took effect
        os._exit(1)


def _child(fn, item, conn, inherited, parent) -> None:
    try:
        for other in inherited:  # the receiving ends: ours and the running siblings'
            other.close()
        _die_with(parent)
        import torch
        torch.set_num_threads(1)
        conn.send(("ok", fn(item)))
    except BaseException as exc:  # noqa: BLE001 - everything goes back to the parent
        text, tb = f"{type(exc).__name__}: {exc}", traceback.format_exc()
        try:
            conn.send(("error", text, tb, exc if isinstance(exc, MoghsError) else None))
        except Exception:  # noqa: BLE001 - an exception that does not pickle
            conn.send(("error", text, tb, None))
    finally:
        conn.close()
        os._exit(0)


def forked_map(fn: Callable[[T], R], items: Sequence[T], workers: int) -> list[R]:
    """``[fn(x) for x in items]``, each computed in a child forked for it, at most
    ``workers`` at a time.

    One child per item, so that every item starts from the parent's state at the call and
    none sees what another computed: the results do not depend on ``workers``. An error in
    a child is raised here (a library error as itself, so that its message stays the
    user's), once the running children have ended.
    """
    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    ctx = multiprocessing.get_context("fork")
    results: list = [None] * len(items)
    running: dict = {}  # receiving end -> (process, item index)
    nxt, failure = 0, None
    while running or (nxt < len(items) and failure is None):
        while failure is None and nxt < len(items) and len(running) < workers:
            recv, send = ctx.Pipe(duplex=False)
            p = ctx.Process(target=_child, daemon=True,
                            args=(fn, items[nxt], send, [recv, *running], os.getpid()))
            p.start()
            send.close()
            running[recv] = (p, nxt)
            nxt += 1
        for recv in mp_connection.wait(list(running)):
            p, i = running.pop(recv)
            try:
                msg = recv.recv()  # before join: a large result must not block in the pipe
            except EOFError:
                msg = None
            finally:
                recv.close()
            p.join()
            if failure is not None:
                continue
            if msg is None:
                failure = ForkError(f"a forked design worker died (exit code {p.exitcode}) "
                                    "before it sent its results; out of memory?")
            elif msg[0] == "error":
                _, text, tb, exc = msg
                failure = exc if exc is not None else ForkError(
                    f"a forked design worker failed: {text}\n{tb}")
            else:
                results[i] = msg[1]
    if failure is not None:
        raise failure
    return results
