"""neural-fly's C export (controllers.codegen ``_emit_neural_fly``): ctff-adaptive's printed law
with the learned feedforward phi(x_m) . a, the feature network, the state filters and the
composite law with its gain matrix, compiled with cc -std=c99 -Wall -Wextra -Werror -O2 and
checked against the Python controller: the export's harness on a recorded closed-loop run
(random steps, payload changes, sensor noise), the compiled code in the closed loop (nominal,
a flexible joint with noise; one arm and batched), adapt off, a perturbed constant caught; and
the ring schedule its feedback carries (``ctff-adaptive-structural`` exports it as well).

The system's C compiler is a dependency of these tests, as of tests/test_export.py."""

import dataclasses
import re

import numpy as np
import pytest

from armsim.experiments import export
from armsim.params import ArmParams, SensorParams, SimConfig
from armsim.plant import Plant
from armsim.references import RandomStepsReference
from controllers import registry

pytestmark = pytest.mark.xdist_group("export")
# the harness's bars (export.tolerance_v), restated: float32 neural-fly's is wider (export.py
# FLOAT32_TOLERANCE_V says why); in the closed loop float64 is held to the bars of c:ann's test
BARS = {"float64": 1e-9, "float32": 1e-2}
LOOP_V, LOOP_RAD = 1e-9, 1e-12
FLOAT32_LOOP_RAD = 2e-4  # float32 in the closed loop: 1.2e-5 (nominal) to 5.5e-5 rad measured
DURATION_S = 8.0  # the recorded run (the command's default is 20 s; 8 s has all its events)
FLEX = ArmParams(joint_stiffness_nm_per_rad=454.0, joint_damping_nm_s_per_rad=0.48)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """The source, its recorded vectors, and per precision the code with its harness built."""
    export.compiler()
    src = export.source("neural-fly")
    vectors = export.record(src, export.vector_config(src, DURATION_S))
    folder = tmp_path_factory.mktemp("neural-fly")
    vpath = folder / "vectors.txt"
    export.write_vectors(vpath, vectors, src.name)
    codes = {}
    for precision in BARS:
        code = export.generate(src, precision)
        build = folder / precision
        build.mkdir()
        export._write_sources(code, build)
        codes[precision] = (code, build, export.build_harness(code, build))
    return src, vectors, vpath, codes


def loop(controller, options=None, *, arm=FLEX, noise_std_rad=1e-3, n_arms=1,
         duration_s=3.0):
    """A closed-loop run of a controller by name (random steps, seed 7)."""
    sim = SimConfig(duration_s=duration_s, seed=7)
    ref = RandomStepsReference(seed=7, min_hold_s=0.5, max_hold_s=1.0)
    if n_arms == 1:
        plant = Plant(arm, sensor=SensorParams(noise_std_rad=noise_std_rad), config=sim)
    else:
        arms = [ArmParams(payload_kg=0.0), FLEX, ArmParams(payload_kg=1.5)]
        plant = Plant(arms, sensor=SensorParams(noise_std_rad=noise_std_rad), config=sim,
                      n_arms=n_arms, seeds=[7] * n_arms)
    return plant.run(registry.make_controller(controller, 1e-3, 24.0, n_arms=n_arms,
                                              options=options or {}), ref)


def test_neural_fly_is_exportable_and_named_c_neural_fly():
    assert "neural-fly" in export.exportable()
    assert registry.is_vectorized("c:neural-fly")
    assert registry.spec("c:neural-fly").checkpoint_format == "armsim-neural-fly-controller"
    assert {"checkpoint", "adapt", "precision"} <= set(registry.options_of("c:neural-fly"))


@pytest.mark.parametrize("precision", list(BARS))
def test_the_c_code_matches_python_on_every_sample(exported, precision):
    src, vectors, vpath, codes = exported
    code, _, exe = codes[precision]
    assert len(vectors) == DURATION_S / 1e-3 and np.ptp(vectors.measured_rad) > 0.5
    assert len(vectors.config["payload_events"]) == 3
    assert export.tolerance_v("neural-fly", precision) == BARS[precision]
    result = export.run_harness(exe, vpath, BARS[precision])
    assert result.passed and result.max_error_v <= BARS[precision], result.output


def test_a_perturbed_prior_coefficient_is_caught(exported):
    src, _, vpath, codes = exported
    code, build, _ = codes["float64"]
    a0 = src.build().a0
    text = re.search(r"NF_A0\[\d+\] = \{(.*?)\};", code.source, re.S).group(1)
    assert np.array_equal([float(v) for v in text.replace("\n", " ").split(",")], a0)
    first = repr(float(a0[0]))
    bad = dataclasses.replace(code, source=code.source.replace(
        f"= {{{first},", f"= {{{float(a0[0]) * (1 + 1e-6)!r},", 1))
    assert bad.source != code.source
    folder = build.parent / "perturbed"
    folder.mkdir()
    export._write_sources(bad, folder)
    result = export.run_harness(export.build_harness(bad, folder), vpath, BARS["float64"])
    assert not result.passed and result.max_error_v > BARS["float64"], result.output


def test_every_constant_is_the_objects_printed_exactly(exported):
    src, _, _, codes = exported
    ctrl = src.build()
    code = codes["float64"][0]
    for j, (w, b) in enumerate(ctrl.features.layers):
        block = re.search(rf"NF_W{j}\[{w.shape[0]}\]\[{w.shape[1]}\] = (.*?);", code.source,
                          re.S).group(1)
        assert np.array_equal([float(v) for v in re.findall(r"[-+0-9.e]+", block)],
                              w.ravel())
        assert f"NF_B{j}[{b.size}]" in code.source
    assert f"NF_R0 = {ctrl.law['r0_v2_s']!r};" in code.source
    assert f"NF_AD00 = {float(ctrl.filter.ad[0, 0])!r};" in code.source
    assert f"RING0 = {ctrl.ring.ring0!r};" in code.source  # its feedback's ring schedule
    assert "weights sha256 " + ctrl.info["checkpoint_meta"]["weights_sha256"] in code.header
    f32 = codes["float32"][0]
    includes = re.findall(r"#include\s+(\S+)", f32.source + f32.header)
    assert includes == ['"neural_fly.h"', "<math.h>"]
    assert not re.search(r"\b(malloc|calloc|free|printf|double)\b", f32.source + f32.header)


@pytest.mark.parametrize(("arm", "noise"), [(ArmParams(), 0.0), (FLEX, 1e-3)],
                         ids=["nominal", "flexible-joint+noise"])
def test_c_neural_fly_in_the_loop_gives_pythons_trajectory(arm, noise):
    py = loop("neural-fly", arm=arm, noise_std_rad=noise)
    c64 = loop("c:neural-fly", {"precision": "float64"}, arm=arm, noise_std_rad=noise)
    assert np.ptp(py.angle_rad) > 0.3
    assert np.max(np.abs(c64.voltage_v - py.voltage_v)) < LOOP_V
    assert np.max(np.abs(c64.angle_rad - py.angle_rad)) < LOOP_RAD
    c32 = loop("c:neural-fly", arm=arm, noise_std_rad=noise)  # float32, the default
    assert 0 < np.max(np.abs(c32.angle_rad - py.angle_rad)) < FLOAT32_LOOP_RAD


def test_batched_c_neural_fly_is_each_arms_python_and_single_c():
    py = loop("neural-fly", n_arms=3)
    cb = loop("c:neural-fly", {"precision": "float64"}, n_arms=3)
    for i in range(3):
        assert np.max(np.abs(cb.arm(i).voltage_v - py.arm(i).voltage_v)) < LOOP_V
        assert np.max(np.abs(cb.arm(i).angle_rad - py.arm(i).angle_rad)) < LOOP_RAD
    single = loop("c:neural-fly", {"precision": "float64"}, arm=FLEX)
    assert np.array_equal(cb.arm(1).voltage_v, single.voltage_v)  # the same C, arm by arm


def test_adapt_off_is_the_prior_alone_in_c_too():
    py = loop("neural-fly", {"adapt": False})
    c = loop("c:neural-fly", {"adapt": False, "precision": "float64"})
    assert np.max(np.abs(c.voltage_v - py.voltage_v)) < LOOP_V
    adapting = loop("c:neural-fly", {"precision": "float64"})
    assert np.max(np.abs(adapting.voltage_v - c.voltage_v)) > 1e-4  # the law adapts in C


def test_the_ring_schedule_exports_with_ctff_adaptive_structural():
    """ctff-adaptive-structural's gains file sets ring0_rad; its C runs the ring schedule
    (printed from controllers.schedules.ring_gain) and follows Python exactly."""
    choice = registry.choice("ctff-adaptive-structural")
    assert choice.options.get("ring0_rad") is not None
    py = loop(choice.controller, choice.options, arm=ArmParams(payload_kg=1.2))
    c = loop(f"c:{choice.controller}", {**choice.options, "precision": "float64"},
             arm=ArmParams(payload_kg=1.2))
    assert np.max(np.abs(c.voltage_v - py.voltage_v)) < LOOP_V
    assert np.max(np.abs(c.angle_rad - py.angle_rad)) < LOOP_RAD
    without = loop(choice.controller, {**choice.options, "ring0_rad": None},
                   arm=ArmParams(payload_kg=1.2))
    assert np.max(np.abs(without.voltage_v - py.voltage_v)) > 1e-4  # the schedule acts here


def test_the_export_command_writes_neural_fly(tmp_path, armsim_run):
    out = tmp_path / "nf"
    code, stdout, err = armsim_run("export_controller.py", "--controller", "neural-fly",
                                   "--float64", "--duration", "2", "--out", out)
    assert code == 0, err
    assert {"neural_fly.h", "neural_fly.c", "neural_fly_test.c", "neural_fly_vectors.txt",
            "report.json", "manifest.json"} <= {f.name for f in out.iterdir()}
    assert "2000 samples" in stdout and "pass" in stdout


def test_the_models_own_rates_and_no_ring_schedule_export_too():
    """A law with the model's payload and friction estimates running (model_rates 1) and a
    feedback without the ring schedule: the other branches of the printed law."""
    from controllers import codegen
    from controllers.cloop import CController
    from controllers.neural_fly import DEFAULT_CHECKPOINT
    from controllers.neural_fly.checkpoint import model_of, read_checkpoint
    from controllers.neural_fly.policy import NeuralFlyController

    meta, features, a0, _ = read_checkpoint(DEFAULT_CHECKPOINT)
    arm, motor = model_of(meta, ValueError)
    feedback = {k: v for k, v in meta["feedback"].items() if not k.startswith("ring")}

    def build():
        return NeuralFlyController(features, a0, {**meta["law"], "model_rates": 1.0}, feedback,
                                   1e-3, 24.0, arm=arm, motor=motor)

    ctrl = build()
    assert ctrl.ring.ring0 is None and ctrl.gamma_i > 0
    code = codegen.generate(ctrl, "float64")
    assert "ring_gain" not in code.source and "GAMMA_I" in code.source
    sim = SimConfig(duration_s=3.0, seed=7)
    ref = RandomStepsReference(seed=7, min_hold_s=0.5, max_hold_s=1.0)
    plant = Plant(ArmParams(payload_kg=1.2), sensor=SensorParams(noise_std_rad=1e-3),
                  config=sim)
    py = plant.run(ctrl, ref)
    c = plant.run(CController(code, 1, build()), ref)
    assert abs(ctrl.payload_estimate_kg - 0.5) > 1e-3  # the model's estimate moved
    assert np.max(np.abs(c.voltage_v - py.voltage_v)) < LOOP_V
    assert np.max(np.abs(c.angle_rad - py.angle_rad)) < LOOP_RAD
