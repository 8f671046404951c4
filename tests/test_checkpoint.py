"""The one checkpoint module: every shipped checkpoint loads through its format's schema, and
the errors, summary and period check are the same for all formats."""

import json
import shutil

import pytest

from controllers import checkpoint as ckpt
from controllers.ann import DEFAULT_CHECKPOINT as ANN
from controllers.ann.checkpoint import SCHEMA as ANN_SCHEMA
from controllers.ann_adaptive import DEFAULT_CHECKPOINT as ADAPTIVE
from controllers.ann_adaptive.checkpoint import SCHEMA as ADAPTIVE_SCHEMA
from controllers.ann_mrc import DEFAULT_CHECKPOINT as MRC
from controllers.ann_mrc.checkpoint import SCHEMA as MRC_SCHEMA
from controllers.rl import DEFAULT_POLICY as RL
from controllers.rl.policy import SCHEMA as RL_SCHEMA

SHIPPED = [(ANN_SCHEMA, ANN, 0.001), (ADAPTIVE_SCHEMA, ADAPTIVE, 0.001),
           (MRC_SCHEMA, MRC, 0.02), (RL_SCHEMA, RL, 0.02)]


@pytest.mark.parametrize(("schema", "path", "period"), SHIPPED,
                         ids=lambda v: getattr(v, "format", ""))
def test_shipped_files_load_and_summarise(schema, path, period):
    ck = ckpt.load(schema, path)
    assert ck.json_path == path and ck.period_s == period
    assert ck.meta["format"] == schema.format
    summary = ckpt.summary(schema, ck.meta)
    assert summary and all(key in ck.meta for key in summary)
    ckpt.check_period(ck, period)  # its own period passes


def test_formats_are_distinct_and_refuse_each_other():
    assert len({s.format for s, _, _ in SHIPPED}) == len(SHIPPED)
    for schema, _, _ in SHIPPED:
        for other, path, _ in SHIPPED:
            if other is not schema:
                with pytest.raises(ckpt.CheckpointError, match=f'"format": "{schema.format}"'):
                    ckpt.load(schema, path)


def test_period_check_equal_and_divides():
    ann = ckpt.load(ANN_SCHEMA, ANN)
    with pytest.raises(ckpt.CheckpointError, match="tuned at a control period of 0.001 s; "
                       "it cannot run at 0.002 s"):
        ckpt.check_period(ann, 0.002)
    mrc = ckpt.load(MRC_SCHEMA, MRC)
    ckpt.check_period(mrc, 0.001)  # divides 0.02 s
    ckpt.check_period(mrc, 0.005)
    for dt in (0.003, 0.04):
        with pytest.raises(ckpt.CheckpointError, match=f"the control period {dt:g} s does not "
                           "divide the sample time 0.02 s"):
            ckpt.check_period(mrc, dt)
    with pytest.raises(ckpt.CheckpointError, match="tuned at a sample time of 0.02 s"):
        ckpt.check_period(mrc, 0.001, "equal")


def test_a_schema_check_fails_with_the_one_error_on_one_line(tmp_path):
    for schema, path, _ in SHIPPED:
        folder = tmp_path / schema.format
        folder.mkdir()
        with pytest.raises(ckpt.CheckpointError, match="checkpoint not found"):
            ckpt.load(schema, folder)  # a folder reads DEFAULT_NAME: none there yet
        for suffix in (".json", ".npz"):
            shutil.copy(path.with_suffix(suffix), folder / path.with_suffix(suffix).name)
        copy = folder / path.name
        assert ckpt.load(schema, copy).meta == ckpt.load(schema, path).meta
        meta = json.loads(copy.read_text())
        key = schema.period_key.split(".")
        (meta[key[0]] if len(key) == 2 else meta)[key[-1]] = -1.0
        copy.write_text(json.dumps(meta))
        with pytest.raises(ckpt.CheckpointError) as e:
            ckpt.load(schema, copy)
        assert "\n" not in str(e.value) and str(copy) in str(e.value)
        assert "-1" in str(e.value)
