"""Model-reference training of P controller networks at once, forward and backward by hand in
numpy: the engine of :func:`armsim.training.ann_mrc.train.train_controller` (P = 1) and of the
network-size sweep, which trains every (hidden size, seed) point of a group as one computation.

Points of one hidden size form a block whose weights are stacked (no padding); plant models and
signals are stacked over all points. Every operation computes a point's numbers exactly as for
the point alone, so a point trained in a group gets the bits of its training alone
(``tests/test_batched.py``; plant models of one hidden size, as in the sweep). Bit for bit
matters: 500 epochs of Adam amplify one rounding (1e-16) into weights 0.1 apart and a best loss
0.3 % away, as padding the networks to one size did.

Why by hand: the recurrent loop (300 samples of 256 sequences per step) is a few hundred tiny
operations per epoch. torch spends most of its time dispatching them (and its float64 tanh and
small matmuls are slow on this CPU); numpy with preallocated buffers and a hand-written
backward pass runs the same arithmetic about seven times faster for one network
(``python scripts/bench.py``, "ANN controller training") and stacks P networks at about the
cost of their arithmetic.

The loop in matrices (one column per sequence; it equals ``armsim.training.ann_mrc.net``'s
``closed_loop`` and its autograd gradients to about 1e-13):

* controller input c[k] = [r[k..k-nr+1], y[k..k-ny+1], u[k-1..k-nu], 1]; hidden
  h = tanh(Wt c) (a sigmoid network is the tanh network with halved hidden weights and a
  shifted output bias: sigmoid(z) = (1 + tanh(z/2)) / 2); u[k] = V tanh(w2t . [h, 1]).
* plant input x[k] = [y[k..k-ny'+1], u[k..k-nu'+1], sin y[k], payload sin y[k], payload, 1]
  (the NARX model's differences, standardisation, bias and skip term folded into two
  matrices, :func:`fold_plant`); y[k+1] = w_out . [tanh(A x), x].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from operator import attrgetter

import numpy as np
from tqdm import tqdm

# Adam's constants (torch.optim.Adam's defaults, which the training used before).
BETA1, BETA2, ADAM_EPS = 0.9, 0.999, 1e-8
CLIP_EPS = 1e-6  # torch.nn.utils.clip_grad_norm_: coef = max_norm / (norm + 1e-6)


@dataclass(frozen=True)
class FoldedPlant:
    """A frozen NARX plant model on the plant input x (module doc): y[k+1] = out_w (Hp + n_in,)
    . [tanh(hidden_w (Hp, n_in) x), x]; ny' = ``angle_delays``, nu' = ``voltage_delays``."""

    hidden_w: np.ndarray
    out_w: np.ndarray
    angle_delays: int
    voltage_delays: int

    @property
    def n_inputs(self) -> int:
        return self.angle_delays + self.voltage_delays + 4

    @property
    def hidden(self) -> int:
        return self.hidden_w.shape[0]


def fold_plant(state: dict[str, np.ndarray], angle_delays: int, voltage_delays: int
               ) -> FoldedPlant:
    """Fold a NARX model's state dict (``armsim.training.ann_mrc.narx.NarxPlant``) into matrices.

    Its raw features are f = [y[k], y[k] - y[k-1], ..., u[k..], p, sin y[k], p sin y[k]],
    standardised z = (f - mean) / std, and y[k+1] = y[k] + out_std (w_o . tanh(W_h z + b_h)
    + b_o + w_b . z). Every map is linear in x = [y lags, u lags, sin, p sin, p, 1].
    """
    ny, nu = angle_delays, voltage_delays
    n_in, n_f = ny + nu + 4, ny + nu + 3
    i_sin, i_psin, i_p, i_one = ny + nu, ny + nu + 1, ny + nu + 2, ny + nu + 3
    lf = np.zeros((n_f, n_in))  # raw features from x
    lf[0, 0] = 1.0
    for j in range(ny - 1):
        lf[1 + j, j], lf[1 + j, j + 1] = 1.0, -1.0
    for j in range(nu):
        lf[ny + j, ny + j] = 1.0
    lf[ny + nu, i_p] = lf[ny + nu + 1, i_sin] = lf[ny + nu + 2, i_psin] = 1.0
    arr = {k: np.asarray(v, dtype=float) for k, v in state.items()}
    mean, std = arr["in_mean"], arr["in_std"]
    z = lf / std[:, None]
    z[:, i_one] -= mean / std  # z = Z x
    hidden_w = arr["hidden.weight"] @ z
    hidden_w[:, i_one] += arr["hidden.bias"]
    out_std, b_o = float(arr["out_std"].reshape(-1)[0]), float(arr["out.bias"].reshape(-1)[0])
    skip = arr["bypass.weight"][0] @ z
    skip[i_one] += b_o
    skip *= out_std
    skip[0] += 1.0  # y[k] itself
    return FoldedPlant(hidden_w, np.concatenate([out_std * arr["out.weight"][0], skip]), ny, nu)


def _stack_plants(plants: Sequence[FoldedPlant]) -> tuple[np.ndarray, np.ndarray, int]:
    """(A (P, Hp, n_in), w_out (P, 1, Hp + n_in), Hp), hidden layers padded to the largest."""
    hp, n_in = max(p.hidden for p in plants), plants[0].n_inputs
    a, w = np.zeros((len(plants), hp, n_in)), np.zeros((len(plants), 1, hp + n_in))
    for i, p in enumerate(plants):
        a[i, :p.hidden] = p.hidden_w
        w[i, 0, :p.hidden], w[i, 0, hp:] = p.out_w[:p.hidden], p.out_w[p.hidden:]
    return a, w, hp


class ClosedLoop:
    """P controllers (hidden ``sizes``, adjacent per size: :func:`blocks`; ``delays`` (nr, ny,
    nu); output bound ``supply_v`` V), each with its plant model, over B = ``n_seq`` sequences
    of T = ``n_samples``: the forward pass into preallocated buffers and, if ``keep``
    (training; False for validation), the backward pass."""

    def __init__(self, plants: Sequence[FoldedPlant], sizes: Sequence[int],
                 delays: tuple[int, int, int], supply_v: float, n_seq: int, n_samples: int,
                 keep: bool = True) -> None:
        if len({(p.angle_delays, p.voltage_delays) for p in plants}) != 1:
            raise ValueError("the plant models of one group must share their delays")
        self.A, self.w_out, self.hp = _stack_plants(plants)
        self.ny_p, self.nu_p = plants[0].angle_delays, plants[0].voltage_delays
        self.nr, self.ny, self.nu = delays
        self.n_c = sum(delays) + 1  # controller inputs and the constant 1
        self.blocks = blocks(sizes)
        self.P, self.B, self.T, self.V, self.keep = len(plants), n_seq, n_samples, supply_v, keep
        P, B, T, n_in = self.P, n_seq, n_samples, plants[0].n_inputs
        rows = T if keep else 1  # without backward pass, one row of each buffer, reused
        self.x0 = self.hp  # plant inputs start after the plant's hidden rows
        self.i_sin = self.x0 + self.ny_p + self.nu_p
        # controller inputs, every sample (the references filled per forward)
        self.cin = np.zeros((T + 1, P, self.n_c, B))
        self.cin[:, :, -1] = 1.0
        self.hb = []  # per block: controller hidden outputs and 1
        for sl, h in self.blocks:
            self.hb.append(np.zeros((rows, sl.stop - sl.start, h + 1, B)))
            self.hb[-1][:, :, h] = 1.0
        self.th = np.zeros((rows, P, 1, B))  # tanh of the output layer
        # plant model: [hidden outputs, inputs] per sample (row T: the last output only)
        self.pb = np.zeros((T + 1, P, self.hp + n_in, B))
        self.pb[:, :, self.x0 + n_in - 1] = 1.0
        self.y = np.zeros((T, P, B))  # y[k+1], k = 0..T-1
        if keep:
            self.gy, self.gu = np.zeros((T + 1, P, 1, B)), np.zeros((T + 1, P, 1, B))
            self.g_q, self.g_x = np.zeros((P, self.hp + 1, B)), np.zeros((P, n_in, B))
            self.g_c = np.zeros((P, self.n_c, B))
            self.g_small, self.g_small2, self.g_a = (np.zeros((P, 1, B)) for _ in range(3))
            self.g_h = [np.zeros((sl.stop - sl.start, h, B)) for sl, h in self.blocks]
            self._tmp_wt = [np.zeros((sl.stop - sl.start, h, self.n_c)) for sl, h in self.blocks]
            self._tmp_w2 = [np.zeros((sl.stop - sl.start, 1, h + 1)) for sl, h in self.blocks]

    def forward(self, wt: Sequence[np.ndarray], w2t: Sequence[np.ndarray], r: np.ndarray,
                payload: np.ndarray) -> np.ndarray:
        """Angles y[1..T] (T, P, B) of the loops from rest at 0, for references r (P, B, T),
        payloads (P, B) in kg and per block the tanh form's weights: wt (P_b, H_b, n_c) on the
        controller inputs, w2t (P_b, 1, H_b + 1) on [hidden, 1]."""
        nr, ny, nu, T, V = self.nr, self.ny, self.nu, self.T, self.V
        ny_p, nu_p, x0, hp = self.ny_p, self.nu_p, self.x0, self.hp
        ctrl = [(sl, h, hb, wt_b, w2_b) for (sl, h), hb, wt_b, w2_b
                in zip(self.blocks, self.hb, wt, w2t, strict=True)]
        cin, th, pb, keep = self.cin, self.th, self.pb, self.keep
        r_t = np.moveaxis(r, 2, 0)  # (T, P, B)
        for j in range(nr):  # r[k-j], held at r[0] before the start
            cin[j:T, :, j] = r_t[:T - j]
            cin[:j, :, j] = r_t[0]
        pb[:, :, x0 + ny_p + nu_p + 2] = payload
        p_row = payload[:, None, :]
        u_at, y_at = x0 + ny_p, x0  # the plant's u[k] and y[k] rows
        matmul, tanh = np.matmul, np.tanh
        for k in range(T):
            i = k if keep else 0
            a = th[i]
            for sl, h_b, hb, wt_b, w2_b in ctrl:
                h = hb[i, :, :h_b]
                matmul(wt_b, cin[k, sl], out=h)
                tanh(h, out=h)
                matmul(w2_b, hb[i], out=a[sl])
            tanh(a, out=a)
            u = pb[k, :, u_at:u_at + 1]
            np.multiply(a, V, out=u)
            for j in range(1, min(nu_p, T - k)):  # u[k] into the later samples' delay lines
                pb[k + j, :, u_at + j] = u[:, 0]
            for j in range(min(nu, T - k - 1)):
                cin[k + 1 + j, :, nr + ny + j] = u[:, 0]
            t = pb[k, :, :hp]
            matmul(self.A, pb[k, :, x0:], out=t)
            tanh(t, out=t)
            y = pb[k + 1, :, y_at:y_at + 1]
            matmul(self.w_out, pb[k], out=y)
            self.y[k] = y[:, 0]
            for j in range(1, min(ny_p, T - k - 1)):
                pb[k + 1 + j, :, y_at + j] = y[:, 0]
            for j in range(min(ny, T - k - 1)):
                cin[k + 1 + j, :, nr + j] = y[:, 0]
            s = pb[k + 1, :, self.i_sin:self.i_sin + 1]
            np.sin(y, out=s)
            np.multiply(s, p_row, out=pb[k + 1, :, self.i_sin + 1:self.i_sin + 2])
        return self.y

    def backward(self, g_y: np.ndarray, wt: Sequence[np.ndarray], w2t: Sequence[np.ndarray]
                 ) -> list[tuple[np.ndarray, np.ndarray]]:
        """Gradients of a loss with dloss/dy[k+1] = ``g_y`` (T, P, B), through the last
        :meth:`forward`: per block, (dloss/dwt (P_b, H_b, n_c), dloss/dw2t (P_b, 1, H_b + 1))."""
        nr, ny, nu, T, V = self.nr, self.ny, self.nu, self.T, self.V
        ny_p, nu_p, x0, hp = self.ny_p, self.nu_p, self.x0, self.hp
        cin, th, pb, gy, gu = self.cin, self.th, self.pb, self.gy, self.gu
        gy[0] = 0.0
        gy[1:, :, 0] = g_y
        gu[:] = 0.0
        g_x, g_c, s1, s2, g_a = self.g_x, self.g_c, self.g_small, self.g_small2, self.g_a
        g_q = self.g_q  # [(1 - t^2) dloss/dy[k+1], dloss/dy[k+1]] of the plant step
        # x[k] -> y[k+1] is linear in [t * w_o, x]: fold w_o into A^T, append the skip row
        a_t = np.concatenate([self.A.transpose(0, 2, 1) * self.w_out[:, :, None, :hp][:, 0],
                              self.w_out[:, 0, hp:, None]], axis=2)
        # per block: w2 on the hidden units (P_b, H_b), folded into wt^T; the gradients
        w2_h = [w2_b[:, 0, :h_b] for (_, h_b), w2_b in zip(self.blocks, w2t, strict=True)]
        wt_t = [np.ascontiguousarray(wt_b.transpose(0, 2, 1) * w2[:, None, :])
                for wt_b, w2 in zip(wt, w2_h, strict=True)]
        g_wt, g_w2 = [np.zeros_like(w) for w in wt], [np.zeros_like(w) for w in w2t]
        p_row = pb[0, :, x0 + ny_p + nu_p + 2][:, None, :]
        matmul, multiply, subtract = np.matmul, np.multiply, np.subtract
        i_sin = ny_p + nu_p
        g_d = g_q[:, :hp]
        for k in range(T - 1, -1, -1):
            # plant step k: y[k+1] = w_out . [tanh(A x[k]), x[k]]
            gyk = gy[k + 1]
            t = pb[k, :, :hp]
            multiply(t, t, out=g_d)
            subtract(1.0, g_d, out=g_d)
            g_d *= gyk
            g_q[:, hp] = gyk[:, 0]
            matmul(a_t, g_q, out=g_x)
            for j in range(min(ny_p, k)):  # down to y[1]: y[0] is the rest state, a constant
                gy[k - j] += g_x[:, j:j + 1]
            for j in range(min(nu_p, k + 1)):
                gu[k - j] += g_x[:, ny_p + j:ny_p + j + 1]
            if k >= 1:
                multiply(g_x[:, i_sin + 1:i_sin + 2], p_row, out=s1)
                s1 += g_x[:, i_sin:i_sin + 1]
                np.cos(pb[k, :, x0:x0 + 1], out=s2)
                s1 *= s2
                gy[k] += s1
            # controller step k: u[k] = V tanh(w2t . [h, 1]), h = tanh(wt c[k])
            a = th[k]
            multiply(a, a, out=g_a)
            subtract(V, g_a * V, out=g_a)
            g_a *= gu[k]
            for b, (sl, h_b) in enumerate(self.blocks):
                g_ab, hb, g_h, tmp_wt, tmp_w2 = (g_a[sl], self.hb[b], self.g_h[b],
                                                 self._tmp_wt[b], self._tmp_w2[b])
                matmul(g_ab, hb[k].transpose(0, 2, 1), out=tmp_w2)
                g_w2[b] += tmp_w2
                h = hb[k, :, :h_b]
                multiply(h, h, out=g_h)
                subtract(1.0, g_h, out=g_h)
                g_h *= g_ab  # times w2 (folded into wt_t and applied to g_wt at the end)
                matmul(g_h, cin[k, sl].transpose(0, 2, 1), out=tmp_wt)
                g_wt[b] += tmp_wt
                matmul(wt_t[b], g_h, out=g_c[sl])
            for j in range(min(ny, k)):
                gy[k - j] += g_c[:, nr + j:nr + j + 1]
            for j in range(min(nu, k)):
                gu[k - 1 - j] += g_c[:, nr + ny + j:nr + ny + j + 1]
        for g, w2 in zip(g_wt, w2_h, strict=True):
            g *= w2[:, :, None]
        return list(zip(g_wt, g_w2, strict=True))


def blocks(sizes: Sequence[int]) -> list[tuple[slice, int]]:
    """(points, hidden size) of each run of adjacent points of one size."""
    out: list[tuple[slice, int]] = []
    for i, h in enumerate(sizes):
        if out and out[-1][1] == h:
            out[-1] = (slice(out[-1][0].start, i + 1), h)
        elif any(b == h for _, b in out):
            raise ValueError(f"points of one hidden size must be adjacent, got sizes {sizes}")
        else:
            out.append((slice(i, i + 1), h))
    return out


class StackedNets:
    """The parameters of P controller networks (``ControllerNet``), stacked by hidden size:
    per block of one size H, w1 (P_b, H, n), b1 (P_b, H), w2 (P_b, H), b2 (P_b,); and the
    fixed input map M. Points of one size must be adjacent (:func:`blocks`)."""

    def __init__(self, nets: Sequence) -> None:
        first = nets[0]
        self.delays, self.activation = first.delays, first.activation
        self.supply_v = float(first.supply_v)
        if any((n.delays, n.activation, float(n.supply_v)) != (
                self.delays, self.activation, self.supply_v) for n in nets):
            raise ValueError("the networks of one group must share delays, activation "
                             "and supply")
        self.m = first.m.detach().numpy().astype(float)
        self.sizes = [net.hidden.weight.shape[0] for net in nets]
        self.blocks = blocks(self.sizes)
        self.params = []
        for sl, _ in self.blocks:
            part = [n.arrays() for n in nets[sl]]
            self.params.append({
                "w1": np.stack([a["controller.w1"] for a in part]),
                "b1": np.stack([a["controller.b1"] for a in part]),
                "w2": np.stack([a["controller.w2"][0] for a in part]),
                "b2": np.array([float(a["controller.b2"][0]) for a in part])})
        # sigmoid(z) = 0.5 + 0.5 tanh(z / 2): hidden scale s, output scale c and shift d
        self._s, self._c, self._d = (0.5, 0.5, 0.5) if self.activation == "sigmoid" else \
            (1.0, 1.0, 0.0)

    def tanh_form(self) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Per block, wt (P_b, H, n + 1) and w2t (P_b, 1, H + 1) of the loop
        (:class:`ClosedLoop`)."""
        s, c, d = self._s, self._c, self._d
        wts = [np.concatenate([p["w1"] @ self.m, p["b1"][..., None]], axis=2) * s
               for p in self.params]
        w2ts = [np.concatenate([c * p["w2"], (p["b2"] + d * p["w2"].sum(1))[:, None]],
                               axis=1)[:, None, :] for p in self.params]
        return wts, w2ts

    def param_grads(self, grads: Sequence[tuple[np.ndarray, np.ndarray]]
                    ) -> list[dict[str, np.ndarray]]:
        """Per block, the gradients with respect to (w1, b1, w2, b2) from those of the tanh
        form."""
        s, c, d, n = self._s, self._c, self._d, self.m.shape[0]
        return [{"w1": s * (g_wt[:, :, :n] @ self.m.T), "b1": s * g_wt[:, :, n],
                 "w2": c * g2[:, 0, :-1] + d * g2[:, 0, -1:], "b2": g2[:, 0, -1].copy()}
                for g_wt, g2 in grads]

    def point_arrays(self, i: int, params: list[dict] | None = None) -> dict[str, np.ndarray]:
        """Point i's weights as ``ControllerNet.arrays`` names and shapes them."""
        for (sl, _), p in zip(self.blocks, params or self.params, strict=True):
            if sl.start <= i < sl.stop:
                j = i - sl.start
                return {"controller.w1": p["w1"][j].copy(), "controller.b1": p["b1"][j].copy(),
                        "controller.w2": p["w2"][j][None].copy(),
                        "controller.b2": np.array([p["b2"][j]])}
        raise IndexError(i)


class Adam:
    """torch.optim.Adam's update (defaults, no weight decay), elementwise, so P stacked
    points each follow their own Adam exactly; for numpy arrays or torch tensors (updated
    in place; call it under ``torch.no_grad()``)."""

    def __init__(self, params: dict) -> None:
        def zeros(x):  # a new zero array or tensor of x's shape and type
            return (x.detach() if hasattr(x, "detach") else x) * 0.0

        self.m = {k: zeros(v) for k, v in params.items()}
        self.v = {k: zeros(v) for k, v in params.items()}
        self.t = 0

    def step(self, params: dict[str, np.ndarray], grads: dict[str, np.ndarray],
             lr: float) -> None:
        self.t += 1
        bc1 = 1.0 - BETA1 ** self.t
        bc2_sqrt = math.sqrt(1.0 - BETA2 ** self.t)
        for k, g in grads.items():
            m, v = self.m[k], self.v[k]
            m += (g - m) * (1.0 - BETA1)  # torch: exp_avg.lerp_(grad, 1 - beta1)
            v *= BETA2
            v += (1.0 - BETA2) * g * g
            params[k] -= (lr / bc1) * m / (v ** 0.5 / bc2_sqrt + ADAM_EPS)


def clip_per_point(grads: dict[str, np.ndarray], max_norm: float) -> np.ndarray:
    """Scale each point's gradients so that their joint 2-norm is at most ``max_norm``
    (``torch.nn.utils.clip_grad_norm_`` per point); returns the norms before clipping."""
    norm = np.sqrt(sum((g.reshape(g.shape[0], -1) ** 2).sum(1) for g in grads.values()))
    coef = np.minimum(max_norm / (norm + CLIP_EPS), 1.0)
    for g in grads.values():
        g *= coef.reshape((-1,) + (1,) * (g.ndim - 1))
    return norm


def cosine_lr(lr: float, epoch: int, epochs: int, floor_fraction: float = 1 / 20) -> float:
    """The learning rate of an epoch (0-based): cosine from ``lr`` to ``lr * floor_fraction``
    over ``epochs`` (torch's CosineAnnealingLR in closed form)."""
    eta_min = lr * floor_fraction
    return eta_min + (lr - eta_min) * (1.0 + math.cos(math.pi * epoch / epochs)) / 2.0


# what the points of one group must share (everything but hidden size, seed and plant model)
_group_key = attrgetter("epochs", "n_sequences", "batch_size", "n_validation", "sequence_s",
                        "sample_time_s", "learning_rate", "grad_clip", "delays", "activation",
                        "motor.supply_voltage_v")


def train_controllers(plants: Sequence, cfgs: Sequence, progress: bool = False
                      ) -> list[tuple[object, dict]]:
    """Train one controller per ``AnnMrcTrainConfig``, each through its frozen ``NarxPlant`` (the
    same object may repeat), all at once; returns (``ControllerNet``, report) per config.

    The configs may differ in hidden size and seed only. Point i gets exactly what
    ``train_controller(plants[i], cfgs[i])`` gives alone: initial weights from
    ``torch.manual_seed(seed)``, sequences and batch order from ``default_rng([seed, 1])``
    (validation: ``[seed, 2]``), its own clipping and Adam state, its best validation epoch.
    """
    import torch

    from armsim.reference_model import ReferenceModel
    from armsim.training.ann_mrc import net as mrc

    if not cfgs or len(plants) != len(cfgs):
        raise ValueError("need one plant model per config, at least one")
    if len({_group_key(c) for c in cfgs}) != 1:
        raise ValueError("the points of one group must share every training setting but "
                         "the hidden size and the seed")
    order = sorted(range(len(cfgs)), key=lambda i: cfgs[i].hidden)  # blocks of one size
    cfgs, plants = [cfgs[i] for i in order], [plants[i] for i in order]
    cfg0 = cfgs[0]
    supply, refmodel = cfg0.motor.supply_voltage_v, ReferenceModel()

    def sequences(n: int, cfg, rng) -> tuple[np.ndarray, ...]:  # references, payloads, targets
        r, p = mrc.reference_sequences(n, cfg, rng)
        return r, p, mrc.model_reference_targets(r, cfg.sample_time_s, refmodel)

    def new_net(cfg) -> mrc.ControllerNet:
        return mrc.ControllerNet(cfg.hidden, cfg.delays, cfg.activation, supply).double()

    nets, rngs, data, val = [], [], [], []
    for cfg in cfgs:
        torch.manual_seed(cfg.seed)
        rngs.append(np.random.default_rng([cfg.seed, 1]))
        nets.append(new_net(cfg))
        data.append(sequences(cfg.n_sequences, cfg, rngs[-1]))
        val.append(sequences(cfg.n_validation, cfg, np.random.default_rng([cfg.seed, 2])))
    r_all, p_all, tgt_all = (np.stack(x) for x in zip(*data, strict=True))
    vr, vp, vtgt = (np.stack(x) for x in zip(*val, strict=True))
    vtgt = np.ascontiguousarray(np.moveaxis(vtgt, 2, 0))  # (T, P, Nv)
    folded = [fold_plant({k: v.detach().numpy() for k, v in pl.state_dict().items()},
                         pl.angle_delays, pl.voltage_delays) for pl in plants]
    stack = StackedNets(nets)
    n_pts, n_seq, bs, t_len = len(cfgs), cfg0.n_sequences, cfg0.batch_size, r_all.shape[2]
    loops: dict[int, ClosedLoop] = {}  # per batch size (the last batch may be smaller)
    val_loop = ClosedLoop(folded, stack.sizes, cfg0.delays, supply, cfg0.n_validation,
                          t_len, keep=False)

    def point_losses(err: np.ndarray) -> np.ndarray:
        # each point's mean over one contiguous copy: the order of a point trained alone
        return np.array([np.mean(np.ascontiguousarray(err[:, i]) ** 2) for i in range(n_pts)])

    opts = [Adam(p) for p in stack.params]
    points = np.arange(n_pts)[:, None]
    history = [{"epoch": [], "train_loss": [], "val_loss": []} for _ in cfgs]
    best_val = np.full(n_pts, math.inf)
    best = [{k: v.copy() for k, v in p.items()} for p in stack.params]
    epochs = tqdm(range(cfg0.epochs), desc="controller" if n_pts == 1 else
                  f"{n_pts} controllers", unit="epoch", disable=not progress)
    for epoch in epochs:
        lr = cosine_lr(cfg0.learning_rate, epoch, cfg0.epochs)
        perm = np.stack([rng.permutation(n_seq) for rng in rngs])
        losses = []
        for b in range(0, n_seq, bs):
            idx = perm[:, b:b + bs]
            nb = idx.shape[1]
            if nb not in loops:
                loops[nb] = ClosedLoop(folded, stack.sizes, cfg0.delays, supply, nb, t_len)
            wt, w2t = stack.tanh_form()
            y = loops[nb].forward(wt, w2t, r_all[points, idx], p_all[points, idx])
            err = y - np.moveaxis(tgt_all[points, idx], 2, 0)
            losses.append(point_losses(err))
            g = loops[nb].backward(err * (2.0 / err[:, 0].size), wt, w2t)
            for params, grads, opt in zip(stack.params, stack.param_grads(g), opts, strict=True):
                clip_per_point(grads, cfg0.grad_clip)
                opt.step(params, grads, lr)
        wt, w2t = stack.tanh_form()
        v = point_losses(val_loop.forward(wt, w2t, vr, vp) - vtgt)
        better = v < best_val
        best_val = np.where(better, v, best_val)
        for (sl, _), params, kept in zip(stack.blocks, stack.params, best, strict=True):
            for k, arr in params.items():
                kept[k][better[sl]] = arr[better[sl]]
        train = np.mean(losses, axis=0)
        for h, t_i, v_i in zip(history, train, v, strict=True):
            for key, value in zip(h, (epoch + 1, float(t_i), float(v_i)), strict=True):
                h[key].append(value)
        epochs.set_postfix(train=f"{train.min():.3g}", val=f"{v.min():.3g}")
    out = [None] * n_pts
    for i, (cfg, h) in enumerate(zip(cfgs, history, strict=True)):
        out[order[i]] = (new_net(cfg).load_arrays(stack.point_arrays(i, best)), {
            "history": h, "loss_units": "rad^2 (plant model vs reference model)",
            "best_val_loss": float(best_val[i]),
            "best_epoch": int(h["epoch"][int(np.argmin(h["val_loss"]))])})
    return out
