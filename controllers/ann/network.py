"""The neural inverse-dynamics model of arm and motor, linear in the payload, in plain numpy.

The voltage that moves the arm along (angle, speed, acceleration) with payload p::

    V = f0(x) + p * f1(x),    x = (sin th, cos th, w, tanh(w / 0.03 rad/s), alpha, fs, rs)

``fs`` and ``rs`` are the friction and resistance factors the identification data were drawn
with (1 at run time: the nominal plant). Each f_j is one hidden layer of tanh units with a
linear skip, on inputs normalised by the training data's mean ``mu`` and std ``sd``, output
scaled by ``vscale`` (V)::

    f_j(x) = vscale * (a_j . tanh(W_j z + b_j) + l_j . z + c_j),   z = (x - mu) / sd

Why this form: rigid-body dynamics are linear in the mass parameters, so the payload enters
linearly and f1 = dV/dp is the exact regressor of an online payload estimate
(``controllers.ann.policy``); tanh(w / 0.03) gives the network the sign of the speed, which
Coulomb friction switches on. At load the normalisation and the output scale are folded into
one hidden matrix (both networks side by side) and one output matrix: per arm, a (7) x
(7, 2H) product, a tanh and a (2H) x (2H, 2) product. The law is :func:`features_of` and
:func:`parts_of` (compiled, ``armsim.jit``; the run-time controller calls them in its own
compiled law); :func:`features` and :meth:`InverseDynamicsNet.parts` call the same functions
on many rows. Its torch twin, for training only, is ``armsim.training.ann.torch_forward``
(tested equal to 1e-9).
"""

from __future__ import annotations

import numpy as np

from armsim.jit import kernel

FEATURES = ("sin_angle", "cos_angle", "velocity_rad_s", "velocity_sign", "acceleration_rad_s2",
            "friction_factor", "resistance_factor")
N_INPUTS = len(FEATURES)
FRICTION_SPEED_RAD_S = 0.03  # width of the smooth sign of the speed (the Coulomb input)
NET_ARRAYS = ("w0", "b0", "a0", "l0", "c0", "w1", "b1", "a1", "l1", "c1")
ARRAYS = ("mu", "sd", "vscale", *NET_ARRAYS)


@kernel
def features_of(angle_rad, velocity_rad_s, acceleration_rad_s2, friction_factor,
                resistance_factor, z) -> None:
    """One row of the network's raw inputs into ``z`` (7,)."""
    z[0] = np.sin(angle_rad)
    z[1] = np.cos(angle_rad)
    z[2] = velocity_rad_s
    z[3] = np.tanh(velocity_rad_s * (1.0 / FRICTION_SPEED_RAD_S))
    z[4] = acceleration_rad_s2
    z[5] = friction_factor
    z[6] = resistance_factor


@kernel
def hidden_of(wh, bh, z, h) -> None:
    """The hidden layer of one row of raw features z (7,) into ``h`` (2H,): tanh(wh^T z + bh),
    both networks' units, from the folded arrays (``controllers.ann_adaptive`` uses them as
    its basis)."""
    for j in range(bh.size):
        acc = 0.0
        for k in range(z.size):
            acc += z[k] * wh[k, j]
        h[j] = np.tanh(acc + bh[j])


@kernel
def outputs_of(h, ao, lo, co, z):
    """(f0 (V), f1 (V/kg)) from the hidden units ``h`` (its first 2H) and the raw features z."""
    out0, out1 = 0.0, 0.0
    for j in range(ao.shape[0]):
        out0 += h[j] * ao[j, 0]
        out1 += h[j] * ao[j, 1]
    skip0, skip1 = 0.0, 0.0
    for k in range(z.size):
        skip0 += z[k] * lo[k, 0]
        skip1 += z[k] * lo[k, 1]
    return out0 + skip0 + co[0], out1 + skip1 + co[1]


@kernel
def parts_of(wh, bh, ao, lo, co, z, h):
    """(f0 (V), f1 (V/kg)) of one row of raw features z (7,), from the folded arrays; ``h``
    (2H,) scratch for the hidden units."""
    hidden_of(wh, bh, z, h)
    return outputs_of(h, ao, lo, co, z)


@kernel
def _features_rows(th, w, acc, fs, rs, z) -> None:
    for i in range(th.size):
        features_of(th[i], w[i], acc[i], fs[i], rs[i], z[i])


@kernel
def _parts_rows(wh, bh, ao, lo, co, z, out) -> None:
    h = np.empty(bh.size)
    for i in range(z.shape[0]):
        out[0, i], out[1, i] = parts_of(wh, bh, ao, lo, co, z[i], h)


def features(angle_rad, velocity_rad_s, acceleration_rad_s2, friction_factor=1.0,
             resistance_factor=1.0) -> np.ndarray:
    """The network's raw inputs, (N, 7), from floats or (N,) arrays."""
    raw = (angle_rad, velocity_rad_s, acceleration_rad_s2, friction_factor, resistance_factor)
    cols = [np.ascontiguousarray(v, dtype=float) for v in
            np.broadcast_arrays(*(np.atleast_1d(np.asarray(v, dtype=float)) for v in raw))]
    z = np.empty((cols[0].shape[0], N_INPUTS))
    _features_rows(*cols, z)
    return z


def shapes(hidden: int) -> dict[str, tuple[int, ...]]:
    """The shape of every array of a network with ``hidden`` units per part."""
    n = N_INPUTS
    out = {"mu": (n,), "sd": (n,), "vscale": ()}
    for j in "01":
        out.update({f"w{j}": (hidden, n), f"b{j}": (hidden,), f"a{j}": (hidden,),
                    f"l{j}": (n,), f"c{j}": ()})
    return out


class InverseDynamicsNet:
    """The two networks, folded for run time (see the module docstring).

    Args:
        arrays: ``ARRAYS`` (shapes :func:`shapes`); ``sd`` > 0.

    Raises:
        ValueError: missing arrays, shapes that do not fit, NaN or infinite values.
    """

    def __init__(self, arrays: dict[str, np.ndarray]) -> None:
        missing = [k for k in ARRAYS if k not in arrays]
        if missing:
            raise ValueError(f"network arrays lack {', '.join(missing)}")
        a = {k: np.asarray(arrays[k], dtype=float) for k in ARRAYS}
        hidden = a["b0"].shape[0] if a["b0"].ndim == 1 else -1
        for k, shape in shapes(hidden).items():
            if a[k].shape != shape:
                raise ValueError(f"network array {k} has shape {a[k].shape}, expected {shape} "
                                 f"for {hidden} hidden units and {N_INPUTS} inputs")
            if not np.all(np.isfinite(a[k])):
                raise ValueError(f"network array {k} holds NaN or infinite values")
        if not np.all(a["sd"] > 0) or not float(a["vscale"]) > 0:
            raise ValueError("network input std and output scale must be > 0")
        self.arrays, self.hidden = a, hidden
        mu, sd, vs = a["mu"], a["sd"], float(a["vscale"])
        w = np.concatenate([a["w0"], a["w1"]]) / sd  # (2H, n) on the raw features
        self._wh = np.ascontiguousarray(w.T)  # (n, 2H)
        self._bh = np.concatenate([a["b0"], a["b1"]]) - w @ mu
        self._ao = np.zeros((2 * hidden, 2))
        self._ao[:hidden, 0], self._ao[hidden:, 1] = vs * a["a0"], vs * a["a1"]
        skip = np.stack([a["l0"], a["l1"]], axis=1) / sd[:, None]  # (n, 2)
        self._lo = vs * skip
        self._co = vs * (np.array([float(a["c0"]), float(a["c1"])]) - mu @ skip)
        self._ao = np.ascontiguousarray(self._ao)
        self._lo = np.ascontiguousarray(self._lo)
        self._bh = np.ascontiguousarray(self._bh)

    @property
    def folded(self) -> tuple[np.ndarray, ...]:
        """The folded arrays (wh (7, 2H), bh (2H,), ao (2H, 2), lo (7, 2), co (2,)) that
        :func:`parts_of` takes."""
        return self._wh, self._bh, self._ao, self._lo, self._co

    def parts(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """f0 (V) and f1 (V/kg) for raw features z, (N, 7) -> two (N,) arrays."""
        z = np.ascontiguousarray(z, dtype=float)
        out = np.empty((2, z.shape[0]))
        _parts_rows(*self.folded, z, out)
        return out[0], out[1]

    def parts_unfolded(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The same from the stored arrays, term by term (the folding's test)."""
        a = self.arrays
        x = (z - a["mu"]) / a["sd"]
        f = [np.tanh(x @ a[f"w{j}"].T + a[f"b{j}"]) @ a[f"a{j}"] + x @ a[f"l{j}"] + a[f"c{j}"]
             for j in "01"]
        vs = float(a["vscale"])
        return vs * f[0], vs * f[1]

    def voltage(self, z: np.ndarray, payload_kg) -> np.ndarray:
        """V = f0 + p f1 (V) for raw features z (N, 7) and payloads (N,) or one."""
        f0, f1 = self.parts(z)
        return f0 + np.asarray(payload_kg, dtype=float) * f1
