"""The adaptive controller's weights over a long run: random steps, the payload switched every
few seconds, sensor noise (``armsim eval adaptation``; docs/adaptive.md).

The run is the issue's safety case: 10 minutes, a new payload (uniform in 0-2 kg, seeded)
every 5 s, 5e-3 rad of encoder noise, the scoreboard's kind of reference on a seed no tuning
uses. At every control sample the weights' distance from their prior, |theta - theta0|, their
norm |theta| and the payload estimate are recorded (the controller's own state, read after
each sample), so that a drift would show as a rising envelope.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from armsim.errors import UserError
from armsim.params import ArmParams, SensorParams, SimConfig
from armsim.plant import Plant
from armsim.quantity import PAYLOAD_MASS
from armsim.training.cases import TEST_SEEDS, suite_reference


@dataclass(frozen=True)
class SwitchingRun:
    """The long run (defaults: the issue's).

    Attributes:
        duration_s: length (s). switch_every_s: time between payload changes (s).
        payload_range_kg: each new payload uniform in this range.
        noise_std_rad: encoder noise (rad, std).
        seed: the reference's, the noise's and the payloads' seed (never a test seed).
    """

    duration_s: float = 600.0
    switch_every_s: float = 5.0
    payload_range_kg: tuple[float, float] = (0.0, 2.0)
    noise_std_rad: float = 5e-3
    seed: int = 12345

    def __post_init__(self) -> None:
        lo, hi = self.payload_range_kg
        if not 0 <= lo <= hi <= PAYLOAD_MASS.high:
            raise UserError(f"payload range must satisfy 0 <= low <= high <= "
                            f"{PAYLOAD_MASS.high:g} kg, got "
                            f"{self.payload_range_kg}")
        if not 0 < self.switch_every_s < self.duration_s:
            raise UserError(f"the payload switches every {self.switch_every_s:g} s: need 0 < "
                            f"that < the duration ({self.duration_s:g} s)")
        if self.seed in TEST_SEEDS:
            raise UserError(f"seed {self.seed} is a scoreboard test seed; choose another")
        SimConfig(duration_s=self.duration_s)  # checks the duration
        SensorParams(noise_std_rad=self.noise_std_rad)  # checks the noise

    @property
    def events(self) -> list[tuple[float, float]]:
        """(time, payload) of every switch."""
        rng = np.random.default_rng(self.seed)
        times = np.arange(self.switch_every_s, self.duration_s, self.switch_every_s)
        return [(float(t), float(p)) for t, p in
                zip(times, rng.uniform(*self.payload_range_kg, times.size), strict=True)]

    def to_dict(self) -> dict:
        return {**asdict(self), "payload_range_kg": list(self.payload_range_kg)}


class _Recorder:
    """Passes the controller through and records its weights after every sample."""

    def __init__(self, controller, n_samples: int) -> None:
        self.c, self.name = controller, controller.name
        self.reference_model = controller.reference_model
        self.k = 0
        self.distance = np.zeros(n_samples)
        self.norm = np.zeros(n_samples)
        self.payload = np.zeros(n_samples)

    def reset(self) -> None:
        self.c.reset()
        self.k = 0

    def compute(self, t_s, reference_rad, measured_rad):
        u = self.c.compute(t_s, reference_rad, measured_rad)
        w = self.c.weights
        if self.k < self.norm.size:
            self.distance[self.k] = np.linalg.norm(w - self.c.theta0)
            self.norm[self.k] = np.linalg.norm(w)
            self.payload[self.k] = self.c.payload_estimate_kg
        self.k += 1
        return u


def weights_run(controller, run: SwitchingRun) -> dict:
    """``controller`` (one arm with ``weights``, ``theta0`` and ``payload_estimate_kg``: an
    ``AdaptiveNeuralController``) through ``run``: ``{"time_s", "distance", "norm",
    "payload_estimate_kg"}`` per control sample, the trajectory, and a summary (the largest
    distance and norm, per minute and overall; the projection's radius; the RMS of the angle
    from the reference model's output)."""
    config = SimConfig(duration_s=run.duration_s)
    events = run.events
    plant = Plant(ArmParams(payload_kg=0.0), sensor=SensorParams(noise_std_rad=run.noise_std_rad),
                  config=config, seeds=[run.seed])
    n = int(round(run.duration_s / config.control_dt_s))
    rec = _Recorder(controller, n)
    tr = plant.run(rec, suite_reference(run.seed), payload_events=events)
    t = np.arange(n) * config.control_dt_s
    y_model = controller.reference_model.simulate(tr.reference_rad, config.control_dt_s,
                                                  y0=float(tr.angle_rad[0]))
    minute = (t // 60.0).astype(int)
    per_minute = [float(rec.distance[minute == m].max()) for m in range(int(minute.max()) + 1)]
    radius = float(controller.adaptive["radius_v"])
    summary = {"max_distance": float(rec.distance.max()), "max_norm": float(rec.norm.max()),
               "final_distance": float(rec.distance[-1]), "final_norm": float(rec.norm[-1]),
               "theta0_norm": float(np.linalg.norm(controller.theta0)), "radius_v": radius,
               "projection_active_fraction": float(np.mean(rec.distance >= radius * (1 - 1e-9))),
               "max_distance_per_minute": per_minute, "switches": len(events),
               "model_error_rms_rad": float(np.sqrt(np.mean((tr.angle_rad - y_model) ** 2)))}
    return {"time_s": t, "distance": rec.distance, "norm": rec.norm,
            "payload_estimate_kg": rec.payload, "trajectory": tr, "summary": summary}


def plot_weights(path, result: dict, run: SwitchingRun, title: str = "",
                 name: str = "ann-adaptive") -> None:
    """The weights' distance from the prior and their norm (a log axis: the distance is
    orders below the norm), and the payload (true and estimated), against time."""
    from armsim import plots

    t, tr = result["time_s"], result["trajectory"]
    s = result["summary"]
    with plots.figure(path, 2, 1, title or (
            f"{name} weights over {run.duration_s:g} s: payload switched every "
            f"{run.switch_every_s:g} s, noise {run.noise_std_rad:g} rad"),
            figsize=(10, 6), sharex=True) as (_, axes):
        ax = axes[0, 0]
        ax.plot(t, result["norm"], lw=0.6, label="|theta|")
        ax.plot(t, result["distance"], lw=0.6, label="|theta - theta0|")
        ax.axhline(s["radius_v"], color="k", ls="--", lw=0.8, label="projection radius")
        ax.set(ylabel="V (weights on a unitless basis)", yscale="log")
        plots.legend_outside(ax)
        ax = axes[1, 0]
        ax.plot(tr.time_s, tr.payload_kg, lw=0.8, label="payload")
        ax.plot(t, result["payload_estimate_kg"], lw=0.6, label="estimate p_hat")
        ax.set(xlabel="time (s)", ylabel="kg")
        plots.legend_outside(ax)
