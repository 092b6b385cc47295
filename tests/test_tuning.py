"""The path detectors' data-chosen defaults agree with the committed tuning record."""

import json

import pytest

from visnav import segment, thesis
from visnav.experiments import path_detection as pd_exp
from visnav.experiments import tuning


@pytest.fixture(scope="module")
def record():
    return tuning.load_record()


def test_record_holds_every_grid_as_committed(record):
    assert record["command"] == tuning.COMMAND
    assert set(record["grids"]) == set(pd_exp.TUNE_GRIDS), "rerun the tune command for the new grids"
    for name, entry in record["grids"].items():
        assert entry["grid"] == json.loads(json.dumps(pd_exp.TUNE_GRIDS[name])), name
        assert entry["function"] == f"visnav.segment.{tuning.TARGETS[name]}"
        assert set(entry["chosen"]) == set(pd_exp.TUNE_GRIDS[name])
        assert 0.0 < entry["iou"] <= 1.0
        assert all(s.startswith(("camvid_", "synth_train")) for s in entry["sets"]), entry["sets"]
    split = record["split"]
    assert split["train_camvid_sequences"] == list(pd_exp.TRAIN_CAMVID_SEQUENCES)
    assert split["train_synth_seed"] == pd_exp.TRAIN_SYNTH_SEED


def test_code_defaults_equal_the_recorded_choices(record):
    table = tuning.defaults_table(record)
    wrong = table[~table["agrees"]]
    assert wrong.empty, ("defaults differ from " + tuning.COMMAND + ":\n" + wrong.to_string())
    assert len(table) == sum(len(g) for g in pd_exp.TUNE_GRIDS.values())
    # The thesis's own angle stays the default; the training split's choice is used only
    # where an experiment asks for the swept angle.
    theta = table[table["parameter"] == "theta_deg"].iloc[0]
    assert theta["source"].startswith("thesis") and theta["default"] == thesis.value("theta_deg")
    assert pd_exp.SWEPT_THETA_DEG == record["grids"]["theta"]["chosen"]["theta_deg"]


def test_the_network_refines_by_default_exactly_when_the_tune_adopted_it(record):
    import inspect

    entry = record["grids"]["cnn_geometric"]
    default = inspect.signature(segment.detect_path_cnn).parameters[tuning.ADOPTION["cnn_geometric"]].default
    assert default is entry["adopted"] is pd_exp.CNN_REFINES, "rerun tune --only cnn_geometric and follow it"
    # The rule, re-read from the record: no set below the plain network, and a higher mean.
    sets = set(entry["sets"])
    assert sets == set(entry["set_iou"]) == set(entry["unrefined_iou"]) - {"mean"}
    # Every shipped network saw the synthetic training scenes: they guard, they are not averaged.
    assert entry["guard_only"] == list(pd_exp.CNN_GEOMETRIC_GUARD_ONLY) == ["synth_train"]
    scored = sets - set(entry["guard_only"])
    plain = entry["unrefined_iou"]
    assert entry["adopted"] == (all(entry["set_iou"][s] >= plain[s] for s in sets) and entry["iou"] > plain["mean"])
    assert abs(entry["iou"] - sum(entry["set_iou"][s] for s in scored) / len(scored)) < 1e-5
    assert abs(plain["mean"] - sum(plain[s] for s in scored) / len(scored)) < 1e-5


def test_a_drifted_default_is_caught(record):
    drifted = json.loads(json.dumps(record))
    drifted["grids"]["invariant"]["chosen"]["k"] = 9.0
    drifted["grids"]["theta"]["chosen"]["theta_deg"] = 1.0  # a thesis value never drifts with the record
    table = tuning.defaults_table(drifted).set_index(["grid", "parameter"])
    assert not table.loc[("invariant", "k"), "agrees"]
    assert table.loc[("theta", "theta_deg"), "agrees"]


def test_tune_writes_a_record_and_keeps_grids_not_run(tmp_path):
    items = pd_exp.real_items(fast=True, split="train")
    path = tmp_path / "rec.json"
    tuning.run_tune(("invariant",), path=path, items=items)
    table = tuning.run_tune(("color",), path=path, items=items)
    rec = tuning.load_record(path)
    assert list(rec["grids"]) == ["invariant", "color"]
    assert rec["grids"]["invariant"]["sets"] == {"camvid_0016E5": 2, "camvid_0001TP": 2}
    assert rec["grids"]["color"]["chosen"]["k"] in pd_exp.TUNE_GRIDS["color"]["k"]
    assert set(table["grid"]) == {"invariant", "color"}
    assert not list(tmp_path.glob("*.tmp"))


def test_bad_records_are_refused(tmp_path):
    with pytest.raises(FileNotFoundError, match="write it with python -m visnav.experiments.path_detection tune"):
        tuning.load_record(tmp_path / "none.json")
    (tmp_path / "bad.json").write_text('{"choices": {}}')
    with pytest.raises(ValueError, match="must hold a 'grids' mapping"):
        tuning.load_record(tmp_path / "bad.json")
    with pytest.raises(ValueError, match="unknown grid 'nope'"):
        tuning.defaults_table({"grids": {"nope": {"chosen": {}, "function": ""}}})
    assert segment.detect_path_kmeans.__name__ == tuning.TARGETS["kmeans"]
