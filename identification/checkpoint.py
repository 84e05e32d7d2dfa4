"""A fit's progress on disk: every accepted iterate kept, so that an
interrupted fit resumes where it stopped.

`fit(problem, ..., checkpoint=path)` writes a `Journal` to `path` after
every accepted iterate of every stage: the finished stages' outcomes and the
running stage's whole state (Levenberg-Marquardt's iterate, linearisation,
damping and last step; an optax fitter's iterate and optimizer state; the
fit's loss history). `resume=True` reads it back: finished stages are not run
again, the running one continues from its last accepted iterate, and the fit
ends where an uninterrupted one ends (the computation that follows is the
same). The file is keyed by a fingerprint of the problem (its records,
systems, parameters and solver), the fitter and the fit's settings; a file
from another fit is refused (`ResumeRefused`).

Each write goes to a temporary file that then replaces the journal
(`os.replace`), so a kill at any moment leaves the last complete iterate.
The format is NumPy's `.npz` (arrays) with one JSON entry (the rest); it is
not meant to be read by anything else.
"""

import contextlib
import dataclasses
import hashlib
import json
import os
import signal
import threading
from pathlib import Path

import jax
import numpy as np

#: The journal's format, checked on reading.
FORMAT = "frictionjax fit progress 1"


class Interrupted(KeyboardInterrupt):
    """The fit stopped, on request, just after keeping an accepted iterate."""


_stop_requested = [False]


def stop_at_next_iterate(*_) -> None:
    """Ask every running fit with a journal to stop once it has kept its next
    accepted iterate (it raises `Interrupted` there). Usable as a SIGINT
    handler: Python raises `KeyboardInterrupt` wherever the signal lands,
    garbage-collector callbacks included, where it is lost; a request is
    honoured at a point where the progress file is complete."""
    if _stop_requested[0]:  # asked twice: stop now
        raise KeyboardInterrupt
    _stop_requested[0] = True


def clear_stop_request() -> None:
    """Forget a `stop_at_next_iterate` request."""
    _stop_requested[0] = False


@contextlib.contextmanager
def stopping_at_next_iterate():
    """Within: Ctrl-C is `stop_at_next_iterate` (a second one stops at
    once); on leaving, the handler before is back and any request is
    forgotten. For the commands that run fits with a journal."""
    previous = signal.signal(signal.SIGINT, stop_at_next_iterate)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        clear_stop_request()


@contextlib.contextmanager
def interrupt_at_once():
    """Within: Ctrl-C raises `KeyboardInterrupt` at once, where the handler
    was `stop_at_next_iterate` (for a computation that keeps no progress, so
    there is no next kept iterate to wait for). A request made before is
    honoured on entry."""
    if _stop_requested[0]:
        raise Interrupted("stopped on request")
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGINT) is not stop_at_next_iterate
    ):
        yield
        return
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, stop_at_next_iterate)


class ResumeRefused(ValueError):
    """A progress file that belongs to another fit (other records, parameters
    or settings), or that cannot be read."""


def unreadable(path: Path, what: str, error: Exception) -> ResumeRefused:
    """The refusal of a progress file that cannot be read."""
    return ResumeRefused(f"{path}: not a readable {what} ({error})")


def check_owner(path: Path, meta: dict, format: str, key: str, other: str) -> None:
    """Refuse (`ResumeRefused`) the progress file `path`, whose contents are
    `meta`, unless it has the `format` and `key` of this run; `other` says
    what wrote it otherwise (in the message)."""
    if meta.get("format") != format or meta.get("key") != key:
        raise ResumeRefused(
            f"{path} was written by {other}; remove it, or run without --resume"
        )


def fingerprint(problem, fitter, **settings) -> str:
    """A digest of everything that decides a fit's course: the problem's
    PyTree (records, systems, parameters and their start, solver settings),
    the fitter's settings and `settings` (stages, strategy, ...)."""
    digest = hashlib.sha256()
    leaves, structure = jax.tree.flatten(problem)
    digest.update(str(structure).encode())
    for leaf in leaves:
        array = np.asarray(leaf)
        digest.update(f"{array.dtype}{array.shape}".encode())
        digest.update(np.ascontiguousarray(array).tobytes())
    digest.update(_describe(fitter).encode())
    digest.update(json.dumps(settings, sort_keys=True, default=repr).encode())
    return digest.hexdigest()


def _outcome_fields(outcome) -> dict:
    """A finished stage's `identification.fitters.StageOutcome` as the
    journal keeps it (`_outcome_from` reads it back)."""
    where = outcome.distance
    return dict(
        theta=np.asarray(outcome.theta),
        loss=float(outcome.loss),
        iterations=int(outcome.iterations),
        evaluations=int(outcome.evaluations),
        hessian=np.asarray(outcome.hessian),
        residuals=np.asarray(outcome.residuals),
        converged=bool(outcome.converged),
        message=outcome.message,
        distance=None
        if where is None
        else [where.step_se, where.decrease_chi2, where.step_decrease_chi2],
    )


def _outcome_from(stored: dict):
    """The `StageOutcome` that `_outcome_fields` kept."""
    from .convergence import Distance
    from .fitters import StageOutcome

    where = stored["distance"]
    return StageOutcome(
        theta=np.asarray(stored["theta"]),
        loss=float(stored["loss"]),
        iterations=int(stored["iterations"]),
        evaluations=int(stored["evaluations"]),
        hessian=np.asarray(stored["hessian"]),
        residuals=np.asarray(stored["residuals"]),
        converged=bool(stored["converged"]),
        message=stored["message"],
        distance=None if where is None else Distance(*where),
    )


def _describe(fitter) -> str:
    """The fitter's class and settings, without object addresses (an optax
    transformation is named by its class only)."""
    if not dataclasses.is_dataclass(fitter):
        return type(fitter).__name__
    parts = [type(fitter).__name__]
    for item in dataclasses.fields(fitter):
        value = getattr(fitter, item.name)
        text = repr(value) if _plain(value) else _describe(value)
        parts.append(f"{item.name}={text}")
    return ",".join(parts)


def _plain(value) -> bool:
    """A number, string or None, or a plain tuple of them (not a named tuple
    such as an optax transformation, whose repr holds addresses)."""
    if type(value) is tuple:
        return all(_plain(v) for v in value)
    return isinstance(value, (int, float, str, bool, type(None)))


class Journal:
    """The progress file of one fit (module docstring).

    Attributes:
        path: the file.
        history: the fit's loss history as last written (empty for a new
            fit).
        resumed: the journal was read from an earlier run.
    """

    def __init__(self, path: Path, key: str, resume: bool):
        self.path = Path(path)
        self.key = key
        self._finished: dict[str, dict] = {}
        self._running: tuple[str, dict] | None = None
        self.history: list = []
        self.resumed = False
        if resume and self.path.exists():
            self._read()
            self.resumed = True

    def _read(self) -> None:
        try:
            with np.load(self.path, allow_pickle=False) as data:
                arrays = {name: data[name] for name in data.files}
            meta = json.loads(str(arrays.pop("meta")))
        except (OSError, ValueError, KeyError) as error:
            raise unreadable(self.path, "fit progress file", error) from None
        check_owner(
            self.path,
            meta,
            FORMAT,
            self.key,
            "a fit of other experiments, parameters or settings",
        )
        self.history = list(meta["history"])
        for index, (name, scalars) in enumerate(meta["finished"]):
            self._finished[name] = _unpack(scalars, arrays)
        if meta["running"] is not None:
            name, scalars = meta["running"]
            self._running = (name, _unpack(scalars, arrays))

    def stage(self, stage: str, history: list, run):
        """Run `stage` through the journal: `run(saved, save)` runs it (from
        `saved`, a state kept at its last accepted iterate, or afresh where
        `None`; calling `save(state)` after every accepted iterate) and
        returns its `StageOutcome`. A stage that finished before is not run
        again: its kept outcome is returned. `history` is the fit's loss
        history, kept with every write."""
        stored = self._finished.get(stage)
        if stored is not None:
            return _outcome_from(stored)
        outcome = run(
            self.state(stage), lambda state: self.save_state(stage, state, history)
        )
        self.save_finished(stage, _outcome_fields(outcome), history)
        return outcome

    def finished(self, stage: str) -> dict | None:
        """The stored outcome of `stage` where it finished before."""
        return self._finished.get(stage)

    def state(self, stage: str) -> dict | None:
        """The state `stage` was in at its last accepted iterate, where it
        was running when the fit stopped."""
        if self._running is not None and self._running[0] == stage:
            return self._running[1]
        return None

    def save_state(self, stage: str, state: dict, history: list) -> None:
        """Keep `stage`'s state at an accepted iterate (and the history)."""
        self._running = (stage, dict(state))
        self.history = list(history)
        self._write()
        if _stop_requested[0]:
            raise Interrupted(f"stopped after an accepted iterate; kept in {self.path}")

    def save_finished(self, stage: str, outcome: dict, history: list) -> None:
        """Keep `stage`'s outcome: a resumed fit will not run it again."""
        self._finished[stage] = dict(outcome)
        self._running = None
        self.history = list(history)
        self._write()

    def discard(self) -> None:
        """Remove the file (the fit has ended)."""
        self.path.unlink(missing_ok=True)

    def _write(self) -> None:
        arrays: dict = {}
        finished = [
            (name, _pack(f"f{index}.", outcome, arrays))
            for index, (name, outcome) in enumerate(self._finished.items())
        ]
        running = None
        if self._running is not None:
            name, state = self._running
            running = (name, _pack("r.", state, arrays))
        meta = {
            "format": FORMAT,
            "key": self.key,
            "history": [float(h) for h in self.history],
            "finished": finished,
            "running": running,
        }
        arrays["meta"] = np.asarray(json.dumps(meta))
        self.path.parent.mkdir(parents=True, exist_ok=True)
        temporary = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        with open(temporary, "wb") as handle:
            np.savez(handle, **arrays)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, self.path)


def _pack(prefix: str, values: dict, arrays: dict) -> dict:
    """`values`' arrays into `arrays` under `prefix`; the rest returned for
    JSON (a list of arrays, such as an optimizer state's leaves, is kept as
    numbered arrays)."""
    scalars = {}
    for name, value in values.items():
        if isinstance(value, np.ndarray):
            arrays[prefix + name] = value
            scalars[name] = {"array": prefix + name}
        elif isinstance(value, list) and any(isinstance(v, np.ndarray) for v in value):
            names = [f"{prefix}{name}.{i}" for i in range(len(value))]
            for key, item in zip(names, value):
                arrays[key] = np.asarray(item)
            scalars[name] = {"arrays": names}
        elif isinstance(value, (np.floating, np.integer, np.bool_)):
            scalars[name] = {"value": value.item()}
        else:
            scalars[name] = {"value": value}
    return scalars


def _unpack(scalars: dict, arrays: dict) -> dict:
    """The inverse of `_pack`."""
    values = {}
    for name, entry in scalars.items():
        if "array" in entry:
            values[name] = arrays[entry["array"]]
        elif "arrays" in entry:
            values[name] = [arrays[key] for key in entry["arrays"]]
        else:
            values[name] = entry["value"]
    return values
