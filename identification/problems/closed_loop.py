"""A closed loop's records: the carriage under its sampled position loop
(`frictionjax.ClosedLoop`) simulated over each record, the controller part
of the model.

- input error (`loss="input"`, the recommendation of the EMPS benchmark's
  authors for closed-loop data): the simulated controller output against
  the recorded one (`vir`);
- output error (`loss="output"`): the simulated position against the
  measured one, nearly insensitive to the parameters when the loop tracks
  well;
- `"both"`: the two stacked.

Each residual is a relative error in percent of its record's norm
(`100*(y - y_sim)/||y||`), not weighted by a noise level, so the standard
errors scale by the residuals (`noise_known` is False); the residuals of a
closed-loop record are correlated in time, so those are lower bounds.

Reference: A. Janot, M. Gautier, M. Brunot, "Data Set and Reference Models of
EMPS", Workshop on Nonlinear System Identification Benchmarks, 2019.
"""

from collections.abc import Sequence

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from frictionjax import ClosedLoop, SampledRecord
from frictionjax.parameters import canonical

from ..fields import set_values
from ._base import AbstractResidualProblem, ParameterSet, ResidualLayout, Signals
from ._resolve import resolve_parameters

#: What `loss` accepts.
LOSSES = ("input", "output", "both")


class LoopStart(eqx.Module):
    """What a closed-loop simulation of a record starts from.

    Attributes:
        reference: `qg`, m, one per sample.
        history: `(q(-2), q(-1))`, m, solved from the first recorded outputs.
        initial_outputs: the outputs pending at the start (`delay` of them,
            one more with a latency; the first recorded output stands in for
            the unknown earlier ones), V.
        x0: measured position at the start, m.
        v0: the controller's velocity estimate at the start, m/s.
        dt: sample period, s.
        pulses: the record's known input added to the controller's output
            after its saturation, V, one per sample (`None`: the record has
            none).
    """

    reference: Float[Array, " n"]
    history: Float[Array, " 2"]
    initial_outputs: Float[Array, " delay"]
    x0: Float[Array, ""]
    v0: Float[Array, ""]
    dt: float = eqx.field(static=True)
    pulses: Float[Array, " n"] | None = None

    @classmethod
    def from_record(cls, record, controller, gain: float) -> "LoopStart":
        """The start of `record` (`qm`, `qg`, `vir`, `dt` and the pulses as an
        added output, `pulse_output(gain)`) for the loop `controller`: the
        controller's own outputs are `vir` less the pulses."""
        pulses = record.pulse_output(float(gain))
        outputs = record.vir if pulses is None else record.vir - pulses
        history = controller.history_from_record(record.qm, record.qg, outputs)
        velocity = controller.velocity_estimate(record.qm[0], history[1], history[0])
        size = controller.delay + (controller.latency is not None)
        return cls(
            reference=jnp.asarray(record.qg),
            history=jnp.asarray(history),
            initial_outputs=jnp.full((size,), record.vir[0]),
            x0=jnp.asarray(record.qm[0]),
            v0=jnp.asarray(velocity),
            dt=record.dt,
            pulses=None if pulses is None else jnp.asarray(pulses),
        )

    def simulate(self, loop: ClosedLoop) -> SampledRecord:
        """`loop` over this record, from its measured start."""
        carriage = eqx.tree_at(
            lambda c: (c.x0, c.v0), loop.carriage, replace=(self.x0, self.v0)
        )
        return eqx.tree_at(lambda tree: tree.carriage, loop, carriage).simulate(
            self.reference, self.history, self.initial_outputs, self.pulses
        )


class LoopRecord(eqx.Module):
    """One closed-loop experiment, ready to simulate.

    Attributes:
        name: the experiment.
        loop: its closed loop at the starting values.
        start: its record's start (`LoopStart`).
        ts: sample times from the first row, s.
        t: the record's own sample times, s.
        qm: the measured position, m.
        vir: the recorded controller output, V.
        qm_norm, vir_norm: their Euclidean norms over the record.
        paths: where each of the experiment's coordinates lies in `loop`.
        index: the `theta` index of each.
    """

    name: str = eqx.field(static=True)
    loop: ClosedLoop
    start: LoopStart
    ts: Float[Array, " n"]
    t: Float[Array, " n"]
    qm: Float[Array, " n"]
    vir: Float[Array, " n"]
    qm_norm: float = eqx.field(static=True)
    vir_norm: float = eqx.field(static=True)
    paths: tuple = eqx.field(static=True)
    index: tuple = eqx.field(static=True)

    def simulate(self, values) -> SampledRecord:
        """The loop over the record at the fitted `values`."""
        loop = set_values(self.loop, self.paths, [values[i] for i in self.index])
        return self.start.simulate(loop)


class ClosedLoopProblem(AbstractResidualProblem):
    """Input (or output) error of closed-loop records (module docstring).

    Attributes:
        records: one `LoopRecord` per experiment.
        parameters: the fitted parameters.
        loss: `"input"`, `"output"` or `"both"`.
    """

    records: list
    parameters: ParameterSet
    loss: str = eqx.field(static=True, default="input")

    def _parts(self, record: LoopRecord, simulated: SampledRecord) -> list:
        parts = []
        if self.loss in ("input", "both"):
            parts.append(100.0 * (record.vir - simulated.voltage) / record.vir_norm)
        if self.loss in ("output", "both"):
            parts.append(100.0 * (record.qm - simulated.position) / record.qm_norm)
        return parts

    def residuals(self, theta, t_end=None, adjoint=None):
        # The loop is a fixed-step scan: one program serves forward and
        # reverse mode alike, so `adjoint` has nothing to choose.
        del adjoint
        values = self.parameters.values(theta)
        out, oks = [], []
        for record in self.records:
            simulated = record.simulate(values)
            for part in self._parts(record, simulated):
                if t_end is not None:
                    part = jnp.where(record.ts <= t_end, part, 0.0)
                out.append(part)
                oks.append(jnp.all(jnp.isfinite(part)))
        return jnp.concatenate(out), jnp.all(jnp.stack(oks))

    @property
    def size(self) -> int:
        signals = 2 if self.loss == "both" else 1
        return signals * sum(int(r.ts.shape[0]) for r in self.records)

    @property
    def noise_known(self) -> bool:
        return False

    def layout(self) -> ResidualLayout:
        times, series, names = [], [], []
        signals = 2 if self.loss == "both" else 1
        for record in self.records:
            for _ in range(signals):
                times.append(np.asarray(record.ts))
                series.append(np.full(record.ts.shape, len(names)))
                names.append(record.name)
        return ResidualLayout(
            np.concatenate(times), np.concatenate(series), tuple(names)
        )

    def simulate(self, theta) -> list[SampledRecord]:
        """Each record's closed loop at `theta`."""
        return simulated_loops(self, jnp.asarray(theta, dtype=float))

    def placements(self) -> dict:
        return {r.name: list(zip(r.index, r.paths)) for r in self.records}

    def systems_at(self, theta) -> dict:
        values = np.asarray(self.parameters.values(jnp.asarray(theta, dtype=float)))
        return {
            r.name: set_values(r.loop, r.paths, [float(values[i]) for i in r.index])
            for r in self.records
        }

    def signals(self, theta) -> list[Signals]:
        """Position, velocity (central differences of the sampled positions,
        measured and simulated alike) and force (`gtau*vir` against
        `gtau*u_sim`) of each record at `theta`."""
        out = []
        values = np.asarray(self.parameters.values(jnp.asarray(theta, dtype=float)))
        for record, simulated in zip(self.records, self.simulate(theta)):
            loop = set_values(
                record.loop, record.paths, [values[i] for i in record.index]
            )
            gain = float(loop.carriage.gain)
            dt = record.start.dt
            qm, position = np.asarray(record.qm), np.asarray(simulated.position)
            out.append(
                Signals(
                    name=record.name,
                    t=np.asarray(record.t),
                    measured={
                        "position": qm,
                        "velocity": np.gradient(qm, dt),
                        "force": gain * np.asarray(record.vir),
                    },
                    simulated={
                        "position": position,
                        "velocity": np.gradient(position, dt),
                        "force": gain * np.asarray(simulated.voltage),
                    },
                    ok=bool(np.all(np.isfinite(position))),
                )
            )
        return out

    def curves(self, residuals) -> dict:
        """`{name: (t, vir, u_sim)}` of each record's controller output (the
        input error's signal), from the residuals."""
        out, offset = {}, 0
        for record in self.records:
            n = int(record.ts.shape[0])
            r = np.asarray(residuals[offset : offset + n])
            vir = np.asarray(record.vir)
            model = vir - r * record.vir_norm / 100
            out[record.name] = (np.asarray(record.t), vir, model)
            offset += n * (2 if self.loss == "both" else 1)
        return out

    def objective_scale(self, mask):
        """`sum((y/||y||)^2)` over the residuals of `mask` times 1e4: what
        makes the learned laws' objective `0.5*(relative error in %)^2` of
        the masked rows (`identification.fit_learned`)."""
        reference = []
        for record in self.records:
            if self.loss in ("input", "both"):
                reference.append(100.0 * record.vir / record.vir_norm)
            if self.loss in ("output", "both"):
                reference.append(100.0 * record.qm / record.qm_norm)
        reference = jnp.concatenate(reference)
        return jnp.sum(jnp.where(mask, jnp.square(reference), 0.0)) / 1e4

    def holdout_split(self, fraction: float) -> tuple[np.ndarray, float]:
        """The last `fraction` of each record's rows (from row
        `round((1 - fraction)*rows)`), where a learned fit validates; and the
        time of the first such row, s from the record's start (the last
        row's time where there is none)."""
        layout = self.layout()
        held = np.zeros(layout.times.shape, dtype=bool)
        ends = []
        for series in np.unique(layout.series):
            where = np.flatnonzero(layout.series == series)
            first = (
                int(round((1.0 - fraction) * where.size)) if fraction else where.size
            )
            held[where[first:]] = True
            times = layout.times[where]
            ends.append(times[first] if first < where.size else times[-1])
        return held, float(max(ends))


@eqx.filter_jit
def simulated_loops(problem: ClosedLoopProblem, theta):
    """Each record's closed loop at `theta`, compiled once per problem shape."""
    values = problem.parameters.values(theta)
    return [record.simulate(values) for record in problem.records]


def closed_loop_problem(
    experiments: Sequence,
    params: Sequence[str],
    per_experiment: Sequence[str] = (),
    loss: str = "input",
    norm_fraction: float = 1.0,
) -> ClosedLoopProblem:
    """The least-squares problem of closed-loop `experiments`.

    Args:
        experiments: `identification.Experiment`s whose systems are
            `frictionjax.ClosedLoop`s and whose records have `t`, `qm`, `qg`,
            `vir`, `dt` and `pulse_output(gain)` (an
            `identification.emps.EMPSRecord`).
        params: the names fitted, shared by every experiment (`"M"`, `"Fc"`,
            `"offset"`, `"latency"`, a full path).
        per_experiment: names fitted once per experiment.
        loss: `"input"`, `"output"` or `"both"` (module docstring).
        norm_fraction: the leading fraction of each record whose norm scales
            its residuals (all of it by default; a learned fit's fitted
            rows, so that what it holds out weighs nothing in its objective).

    Raises:
        ValueError: an unknown `loss`, a name no loop has (naming the
            experiment and the field).
    """
    if loss not in LOSSES:
        raise ValueError(f"loss: expected one of {LOSSES}, got {loss!r}")
    experiments = [e.with_system(canonical(e.system)) for e in experiments]
    parameters, placement = resolve_parameters(experiments, params, per_experiment)
    records = []
    for experiment in experiments:
        record, loop = experiment.record, experiment.system
        rows = max(1, int(round(norm_fraction * len(record.t))))
        start = LoopStart.from_record(
            record, loop.controller, float(loop.carriage.gain)
        )
        placed = placement[experiment.name]
        records.append(
            LoopRecord(
                name=experiment.name,
                loop=loop,
                start=start,
                ts=jnp.asarray(record.t - record.t[0]),
                t=jnp.asarray(record.t),
                qm=jnp.asarray(record.qm),
                vir=jnp.asarray(record.vir),
                qm_norm=float(np.linalg.norm(record.qm[:rows])),
                vir_norm=float(np.linalg.norm(record.vir[:rows])),
                paths=tuple(path for _, path in placed),
                index=tuple(i for i, _ in placed),
            )
        )
    return ClosedLoopProblem(records=records, parameters=parameters, loss=loss)
