"""The interface every mechanism implements: any number of degrees of freedom
and of friction contacts.

The state of a mechanism with `n = dofs` degrees of freedom and contacts
`1..c` is one flat vector

    y = [q_1..q_n, qd_1..qd_n, z_1, ..., z_c]

of generalised positions (m or rad), their velocities, and each contact's
internal friction state (`z_i` has its law's `state_size`, possibly 0), in
the order of `contacts`. Each contact sees a sliding velocity
`vrel_i(t, q, qd)`, linear in `qd` (`vrel_i = w_i(t, q) . qd`); its force
`F_i` opposes that velocity and, by virtual power (`-F_i*vrel_i` is the
power it draws), enters the equations of motion as the generalised force
`-w_i*F_i`:

    M(t, q) qdd = Q(t, q, qd) - W(t, q)^T F,    W = d vrel / d qd,

with `Q` every other generalised force (inputs, springs, dampers, Coriolis
and gravity terms). A mechanism gives `mass_matrix` and
`generalised_forces`, or its accelerations directly (`accelerations`), and
`W` is derived from `contact_velocities` by forward-mode differentiation.
The one-degree-of-freedom systems (`AbstractSystem`) are the case `n = 1`,
`c = 1`.
"""

import abc
import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
from jaxtyping import Array, ArrayLike, Float

from ..friction import AbstractFriction
from ..parameters import check_bounds


class AbstractMechanism(eqx.Module):
    """A mechanism with `dofs` degrees of freedom and friction contacts.

    Subclasses set the class variable `dofs`, and give their contacts' laws
    as fields (`contacts` collects them), `contact_velocities` (unless
    contact `i` sees velocity `i`),
    `input_force`, `initial_positions`,
    `default_duration`, `position_scale`, and either `mass_matrix` with
    `generalised_forces` or `accelerations`.
    """

    dofs: eqx.AbstractClassVar[int]

    #: The unit of the generalised positions (`"m"`; `"rad"` for joints,
    #: whose velocities are then rad/s and their "forces" torques in N m).
    position_unit = "m"

    def __check_init__(self):
        # every mechanism's declared bounds (`frictionjax.parameter`)
        check_bounds(self)

    @property
    def contact_names(self) -> tuple[str, ...]:
        """The fields that hold the contacts' laws, in the order of the
        state: every field whose value is a friction law, in declaration
        order (the paths a fit names their parameters by)."""
        return tuple(
            f.name
            for f in dataclasses.fields(self)
            if isinstance(getattr(self, f.name, None), AbstractFriction)
        )

    @property
    def contacts(self) -> tuple[AbstractFriction, ...]:
        """The friction law of each contact, in the order of the state."""
        return tuple(getattr(self, name) for name in self.contact_names)

    def contact_velocities(
        self, t: ArrayLike, q: Float[Array, " dofs"], qd: Float[Array, " dofs"]
    ) -> Float[Array, " contacts"]:
        """The sliding velocity each contact sees, m/s or rad/s; linear in
        `qd` (its derivative in `qd` is each contact's force direction).
        By default contact `i` sees velocity `i` (a law at each joint or on
        each body), which needs one contact per degree of freedom."""
        del t, q
        if len(self.contacts) != self.dofs:
            raise NotImplementedError(
                f"{type(self).__name__} has {len(self.contacts)} contacts for "
                f"{self.dofs} degrees of freedom: give contact_velocities"
            )
        return qd

    @abc.abstractmethod
    def input_force(self, t: ArrayLike, q=None) -> Float[Array, "*inputs"]:
        """The external drive at time `t` (s): N or N m, one value per input
        (a scalar for a single input)."""

    def input_at(
        self, t: ArrayLike, y: Float[Array, " state"]
    ) -> Float[Array, "*inputs"]:
        """`input_force` at time `t` (s) and state `y`."""
        return self.input_force(t, y[: self.dofs])

    @abc.abstractmethod
    def initial_positions(self) -> Float[Array, " dofs"]:
        """Generalised positions at t = 0, m or rad."""

    @property
    @abc.abstractmethod
    def default_duration(self) -> float:
        """The default simulation horizon for this mechanism, s."""

    @property
    @abc.abstractmethod
    def position_scale(self) -> float:
        """The typical displacement that absolute tolerances are relative to
        (`SolverConfig.atol` is in this unit), m or rad."""

    def mass_matrix(
        self, t: ArrayLike, q: Float[Array, " dofs"]
    ) -> Float[Array, "dofs dofs"]:
        """`M(t, q)`, symmetric positive definite, kg or kg m^2."""
        raise NotImplementedError(
            f"{type(self).__name__} gives neither mass_matrix nor accelerations"
        )

    def generalised_forces(
        self, t: ArrayLike, q: Float[Array, " dofs"], qd: Float[Array, " dofs"]
    ) -> Float[Array, " dofs"]:
        """`Q(t, q, qd)`: every generalised force but friction, N or N m."""
        raise NotImplementedError(
            f"{type(self).__name__} gives neither generalised_forces nor accelerations"
        )

    def contact_directions(
        self, t: ArrayLike, q: Float[Array, " dofs"], qd: Float[Array, " dofs"]
    ) -> Float[Array, "contacts dofs"]:
        """`W = d vrel / d qd`: row `i` maps the velocities to contact `i`'s
        sliding velocity, and its transpose maps that contact's force to
        generalised forces."""
        return jax.jacfwd(lambda u: self.contact_velocities(t, q, u))(qd)

    def accelerations(
        self,
        t: ArrayLike,
        q: Float[Array, " dofs"],
        qd: Float[Array, " dofs"],
        friction_forces: Float[Array, " contacts"],
    ) -> Float[Array, " dofs"]:
        """`qdd` (m/s^2 or rad/s^2) from `M qdd = Q - W^T F`; a Cholesky
        solve (lineax), since `M` is symmetric positive definite."""
        directions = self.contact_directions(t, q, qd)
        forces = self.generalised_forces(t, q, qd) - directions.T @ friction_forces
        operator = lx.MatrixLinearOperator(
            self.mass_matrix(t, q), lx.positive_semidefinite_tag
        )
        return lx.linear_solve(operator, forces, lx.Cholesky()).value

    def initial_velocities(self) -> Float[Array, " dofs"]:
        """Generalised velocities at t = 0 (at rest unless overridden)."""
        return jnp.zeros((self.dofs,))

    def position_scales(self) -> Float[Array, " dofs"]:
        """Typical magnitude of each position (and of its velocity), m or
        rad; `position_scale` for every one unless overridden."""
        return jnp.full((self.dofs,), self.position_scale, dtype=float)

    def jump_ts(self) -> Float[Array, " kinks"] | None:
        """Times (s) where the input has kinks; `None` if smooth."""
        return None

    def contact_states(self, y: Float[Array, " state"]) -> list[Float[Array, " s"]]:
        """Each contact's internal state, sliced out of the state `y`."""
        start = 2 * self.dofs
        states = []
        for law in self.contacts:
            states.append(y[start : start + law.state_size])
            start += law.state_size
        return states

    def initial_state(self) -> Float[Array, " state"]:
        """`[q0, qd0, z0_1, ..., z0_c]` with every friction state relaxed."""
        q0 = jnp.reshape(jnp.asarray(self.initial_positions(), dtype=float), (-1,))
        qd0 = jnp.reshape(jnp.asarray(self.initial_velocities(), dtype=float), (-1,))
        return jnp.concatenate(
            [q0, qd0, *(law.initial_state() for law in self.contacts)]
        )

    def _contact_terms(self, t, y):
        """Each contact's force and the rate of its state at `y`."""
        n = self.dofs
        vrel = self.contact_velocities(t, y[:n], y[n : 2 * n])
        pairs = list(enumerate(zip(self.contacts, self.contact_states(y))))
        forces = jnp.stack([law.force(vrel[i], z) for i, (law, z) in pairs])
        rates = [jnp.atleast_1d(law.state_rhs(vrel[i], z)) for i, (law, z) in pairs]
        return forces, rates

    def vector_field(self, t, y, args=None) -> Float[Array, " state"]:
        """`dy/dt` (diffrax signature)."""
        del args
        n = self.dofs
        q, qd = y[:n], y[n : 2 * n]
        forces, rates = self._contact_terms(t, y)
        qdd = self.accelerations(t, q, qd, forces)
        return jnp.concatenate([qd, qdd, *rates])

    def contact_forces(self, t, y) -> Float[Array, " contacts"]:
        """Each contact's friction force (N or N m) at state `y`."""
        return self._contact_terms(t, y)[0]

    def friction_force(self, t, y) -> Float[Array, "*contacts"]:
        """The friction forces at state `y`: one per contact (N or N m)."""
        return self.contact_forces(t, y)

    def state_scale(self) -> Float[Array, " state"]:
        """Typical magnitude of each state, for per-state absolute tolerances."""
        scales = self.position_scales()
        return jnp.concatenate(
            [scales, scales, *(law.state_scale() for law in self.contacts)]
        )
