"""Checkpoints as data: a format that loading cannot turn into code execution.

Run directories travel: a colleague's run, the committed ``results/`` of this
repository. Unpickling such a file can run arbitrary code, so a checkpoint is
written with ``torch.save`` and read back only with ``torch.load(weights_only=True)``,
whose unpickler admits tensors, numbers, strings, bytes and containers and
nothing callable. An algorithm's state must therefore be made of those (the
numpy RNG state is a dict of ints; network and optimiser state dicts are tensors).

Version 1 of the run format stored pickled checkpoints; they are refused, never
loaded, with a message that says what is still usable.
"""

from __future__ import annotations

import io
from typing import Any

from moghs.errors import MoghsError

MAGIC = b"MOGHS-CKPT-2\n"


class CheckpointError(MoghsError, ValueError):
    """A stored checkpoint that cannot be loaded safely or is damaged."""


def encode(state: Any) -> bytes:
    import torch
    buf = io.BytesIO()
    buf.write(MAGIC)
    torch.save(state, buf)
    return buf.getvalue()


def decode(blob: bytes) -> Any:
    import pickle

    import torch
    if not blob.startswith(MAGIC):
        if blob[:1] == b"\x80":
            raise CheckpointError(
                "the checkpoint is a pickle (written by moghs before format 2); it is not loaded, "
                "since unpickling a received file can execute code. The run's evaluations and front "
                "stay readable (runs show, metrics, report), but it cannot be resumed")
        raise CheckpointError("the checkpoint is not in moghs' checkpoint format")
    try:
        return torch.load(io.BytesIO(blob[len(MAGIC):]), weights_only=True)
    except pickle.UnpicklingError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else "unsupported content"
        raise CheckpointError(f"the checkpoint holds something other than tensors and plain data "
                              f"({first}); it was not loaded") from None
    except (RuntimeError, EOFError, ValueError, OSError) as exc:
        raise CheckpointError(f"the checkpoint is damaged ({type(exc).__name__}: {exc})") from None
