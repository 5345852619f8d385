"""The saved state of a stepper: :class:`StepperState` and its exact binary form.

What :meth:`Stepper.get_state <gearbox.transient.stepper.Stepper.get_state>` returns and
:meth:`~gearbox.transient.stepper.Stepper.set_state` restores (FMI state handling), and the
bytes of :meth:`~gearbox.transient.stepper.Stepper.serialize` that run logs attach so that
replays restart from the logged state bit for bit.
"""
from __future__ import annotations

import json
import struct
from dataclasses import dataclass

import numpy as np

from ..core.errors import SpecError
from .step_io import StepInputs, frozen

__all__ = ["StepperState"]


@dataclass(frozen=True)
class StepperState:
    """Deep, immutable copy of everything a stepper's future depends on (FMI state handling).

    ``internal`` holds method-specific scalars (e.g. the step size proposed for the next step).
    """

    method: str
    t: float
    theta: float
    q: np.ndarray
    qdot: np.ndarray
    status: str
    steps: int
    rhs_evaluations: int
    rejected_steps: int
    inputs: StepInputs
    internal: tuple = ()
    message: str = ""

    _MAGIC = b"GEARBOX-STEPPER\x00"
    _VERSION = 1

    def to_bytes(self) -> bytes:
        """Self-describing binary form: magic, JSON header, raw float64 arrays (exact)."""
        inp = self.inputs
        header = {"version": self._VERSION, "method": self.method, "t": self.t,
                  "theta": self.theta, "status": self.status, "steps": self.steps,
                  "rhs_evaluations": self.rhs_evaluations, "rejected_steps": self.rejected_steps,
                  "internal": [list(kv) for kv in self.internal], "message": self.message,
                  "speed_hz": inp.speed_hz, "speed_hz_end": inp.speed_hz_end,
                  "ste_mode": inp.ste_mode, "n_dof": int(self.q.size),
                  "n_torque": int(inp.torque.size), "n_ste": int(inp.ste.size)}
        text = json.dumps(header).encode("utf-8")
        arrays = np.concatenate([self.q, self.qdot, inp.torque, inp.ste]).astype("<f8")
        return self._MAGIC + struct.pack("<I", len(text)) + text + arrays.tobytes()

    @classmethod
    def from_bytes(cls, data: bytes) -> "StepperState":
        data = bytes(data)
        m = len(cls._MAGIC)
        if data[:m] != cls._MAGIC or len(data) < m + 4:
            raise SpecError([("state", "must be bytes made by Stepper.serialize()",
                             data[:m])])
        (length,) = struct.unpack("<I", data[m:m + 4])
        try:
            h = json.loads(data[m + 4:m + 4 + length].decode("utf-8"))
            arr = np.frombuffer(data[m + 4 + length:], dtype="<f8").astype(float)
            n, g, k = h["n_dof"], h["n_torque"], h["n_ste"]
            if h["version"] != cls._VERSION or arr.size != 2 * n + g + k:
                raise ValueError
        except (ValueError, KeyError, UnicodeDecodeError):
            raise SpecError([("state", "corrupt or incompatible serialized stepper state",
                             f"{len(data)} bytes")]) from None
        inputs = StepInputs(h["speed_hz"], frozen(arr[2 * n:2 * n + g]),
                            frozen(arr[2 * n + g:]), h["ste_mode"], h["speed_hz_end"])
        return cls(h["method"], h["t"], h["theta"], frozen(arr[:n]), frozen(arr[n:2 * n]),
                   h["status"], h["steps"], h["rhs_evaluations"], h["rejected_steps"], inputs,
                   tuple((k, tuple(v) if isinstance(v, list) else v) for k, v in h["internal"]),
                   h["message"])
