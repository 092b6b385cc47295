"""The road network on cameras it never saw: held-out sets with intervals, the ingredients'
ablation on the cross-sequence check, and adaptation from a drive (notebook 02).

* :func:`heldout_table`: every real held-out set (KITTI road, DIPLODOC) with its frame count,
  mean IoU and 95 % bootstrap interval of ``best``, the trained trapezoid
  (:func:`visnav.segment.detect_path_trapezoid`, its shape tuned on the training split) and
  the fixed trapezoid (:func:`visnav.segment.trapezoid_mask` at its defaults), and whether the
  targets (:data:`TARGET_IOU`, :data:`TARGET_MARGIN`) are met.
* :func:`cross_sequence_table`: networks trained without each CamVid training sequence,
  scored on every labelled frame of that sequence (the training split's own check: no held-out
  truth), beside both trapezoids on the same frames; one row per variant and sequence. The
  ablation of the new ingredients is this table for networks built without each of them.
  Recorded in :data:`ABLATION_RECORD` by ``python -m visnav.experiments.road_study ablation``.
* The adaptation record :data:`ADAPTATION_RECORD` (``... road_study adaptation``):
  :mod:`visnav.experiments.road_adapt`'s before / after scores per frame.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from visnav import segment
from visnav.metrics import bootstrap_mean_interval

__all__ = [
    "ABLATION_RECORD",
    "ADAPTATION_RECORD",
    "TARGET_IOU",
    "TARGET_MARGIN",
    "ablation_paragraph",
    "adaptation_summary",
    "cross_sequence_table",
    "fixed_trapezoid",
    "heldout_table",
    "key_figures",
    "targets_paragraph",
    "load_record",
    "write_record",
]

#: Mean IoU asked of ``best`` on each real held-out set.
TARGET_IOU = 0.85
#: Margin asked of ``best`` over the stronger of the two trapezoids on each set.
TARGET_MARGIN = 0.10
_DOCS = Path(__file__).resolve().parents[2] / "docs"
#: The ablation record: :func:`cross_sequence_table` of each variant.
ABLATION_RECORD = _DOCS / "road_ablation.csv"
#: The adaptation record: per-frame before / after IoU.
ADAPTATION_RECORD = _DOCS / "road_adaptation.csv"


def fixed_trapezoid(rgb: np.ndarray) -> segment.PathDetection:
    """The fixed trapezoid: :func:`visnav.segment.trapezoid_mask` at its defaults (not tuned)."""
    m = segment.trapezoid_mask(np.shape(rgb))
    return segment.PathDetection(m, m.copy(), None, None, segment.SeedRegion().box(np.shape(rgb)), True, "trapezoid")


def _methods(net: segment.RoadNet | None) -> dict[str, Callable]:
    best = (lambda x: segment.detect(x, "best")) if net is None else (lambda x: segment.detect_path_cnn(x, model=net))
    return {"best": best, "trained_trapezoid": segment.detect_path_trapezoid, "fixed_trapezoid": fixed_trapezoid}


def _summary(per_frame: dict[str, list[float]], seed: int = 0) -> dict:
    out: dict = {"frames": len(next(iter(per_frame.values())))}
    for m, v in per_frame.items():
        lo, hi = bootstrap_mean_interval(np.asarray(v), seed=seed)
        out.update({f"iou_{m}": float(np.mean(v)), f"{m}_lo95": lo, f"{m}_hi95": hi})
    tt, ft = np.asarray(per_frame["trained_trapezoid"]), np.asarray(per_frame["fixed_trapezoid"])
    stronger = tt if tt.mean() >= ft.mean() else ft
    strong = float(stronger.mean())
    lo, hi = bootstrap_mean_interval(np.asarray(per_frame["best"]) - stronger, seed=seed)
    out.update({"best_minus_stronger_trapezoid": out["iou_best"] - strong, "margin_lo95": lo, "margin_hi95": hi,
                "stronger_trapezoid": "trained" if stronger is tt else "fixed",
                "meets_iou_target": bool(out["iou_best"] >= TARGET_IOU),
                "meets_margin_target": bool(out["iou_best"] - strong >= TARGET_MARGIN)})
    return out


def _scores(items, net: segment.RoadNet | None) -> dict[str, list[float]]:
    from visnav.experiments.path_detection import _iou, _quiet

    return {m: [_iou(_quiet(fn, it.rgb).mask, it) for it in items] for m, fn in _methods(net).items()}


def heldout_table(net: segment.RoadNet | None = None) -> pd.DataFrame:
    """Per real held-out set: frames, mean IoU and 95 % interval of ``best`` (or ``net``), the
    trained and the fixed trapezoid, ``best`` minus the stronger trapezoid (with the interval
    of the per-frame difference) and whether each target is met."""
    from visnav.experiments.path_detection import real_items

    held = real_items(split="test")
    recs = []
    for s in sorted({it.set for it in held}, key=lambda q: [it.set for it in held].index(q)):
        recs.append({"set": s, **_summary(_scores([it for it in held if it.set == s], net))})
    return pd.DataFrame(recs).set_index("set")


def cross_sequence_table(folds: dict[str, dict[str, segment.RoadNet]], fast: bool = False) -> pd.DataFrame:
    """The cross-sequence check of road networks: per variant and CamVid training sequence,
    the variant's network trained without that sequence scored on all its labelled frames
    (:func:`visnav.experiments.path_detection.camvid_train_items`), beside both trapezoids.

    Parameters
    ----------
    folds : dict
        ``{variant: {sequence: RoadNet trained without it}}``.
    """
    from visnav.experiments.path_detection import TRAIN_CAMVID_SEQUENCES, camvid_train_items

    cam = camvid_train_items(fast=fast)
    recs = []
    for variant, nets in folds.items():
        for seq in TRAIN_CAMVID_SEQUENCES:
            net = nets[seq]
            if net.info.get("held_out_sequence") != seq:
                raise ValueError(f"variant {variant!r}: the network for {seq} was not trained without it "
                                 f"(its info: {net.info.get('held_out_sequence')!r})")
            held = [it for it in cam if it.set == f"camvid_{seq}"]
            recs.append({"variant": variant, "held_out_sequence": seq, **_summary(_scores(held, net))})
    return pd.DataFrame(recs)


def adaptation_summary(table: pd.DataFrame) -> pd.DataFrame:
    """Per set of an adaptation record: frames, mean IoU before and after adapting with 95 %
    intervals, and the interval of the per-frame change."""
    recs = []
    for s, g in table.groupby("set", sort=False):
        rec = {"set": s, "frames": len(g)}
        for col in ("before", "after", "trapezoid"):
            v = g[f"iou_{col}"].to_numpy()
            lo, hi = bootstrap_mean_interval(v, seed=0)
            rec.update({f"iou_{col}": float(v.mean()), f"{col}_lo95": lo, f"{col}_hi95": hi})
        d = (g["iou_after"] - g["iou_before"]).to_numpy()
        lo, hi = bootstrap_mean_interval(d, seed=0)
        rec.update({"after_minus_before": float(d.mean()), "change_lo95": lo, "change_hi95": hi,
                    "verdict": "better" if lo > 0 else "worse" if hi < 0 else "not distinguishable"})
        recs.append(rec)
    return pd.DataFrame(recs).set_index("set")


def key_figures(heldout: pd.DataFrame, ablation: pd.DataFrame, adaptation: pd.DataFrame) -> dict[str, dict]:
    """Key figures of the three tables: per held-out set ``best``'s mean IoU, its interval,
    both trapezoids and the margin; per ablation variant and sequence ``best``'s mean IoU;
    per adaptation set the IoU before and after and the change's interval."""
    from visnav.experiments._report import figure

    f: dict[str, dict] = {}
    for s, r in heldout.iterrows():
        n = int(r["frames"])
        f[f"heldout_{s}_frames"] = figure(n, "frames", None, f"{s}: held-out frames with truth")
        for m in ("best", "trained_trapezoid", "fixed_trapezoid"):
            f[f"heldout_{s}_iou_{m}"] = figure(float(r[f"iou_{m}"]), "IoU", None, f"{s} (held out, n={n}): {m}")
        f[f"heldout_{s}_best_lo95"] = figure(float(r["best_lo95"]), "IoU", None, f"{s}: best, 95 % interval, low")
        f[f"heldout_{s}_best_hi95"] = figure(float(r["best_hi95"]), "IoU", None, f"{s}: best, 95 % interval, high")
        f[f"heldout_{s}_margin"] = figure(float(r["best_minus_stronger_trapezoid"]), "IoU", None,
                                          f"{s}: best minus the stronger trapezoid")
    for _, r in ablation.iterrows():
        f[f"cnn_ablation_{r['variant']}_{r['held_out_sequence']}_iou_best"] = figure(
            float(r["iou_best"]), "IoU", None,
            f"cross-sequence check, variant {r['variant']}, {r['held_out_sequence']} held out "
            f"({int(r['frames'])} frames)")
    for s, r in adaptation.iterrows():
        for c in ("before", "after"):
            f[f"adapt_{s}_iou_{c}"] = figure(float(r[f"iou_{c}"]), "IoU", None,
                                             f"{s} ({int(r['frames'])} frames): {c} adapting on one drive")
        f[f"adapt_{s}_change_lo95"] = figure(float(r["change_lo95"]), "IoU", None, f"{s}: change, 95 % low")
        f[f"adapt_{s}_change_hi95"] = figure(float(r["change_hi95"]), "IoU", None, f"{s}: change, 95 % high")
    f["target_iou_heldout"] = figure(TARGET_IOU, "IoU", None, "mean IoU asked on each real held-out set")
    f["target_margin_heldout"] = figure(TARGET_MARGIN, "IoU", None, "margin asked over the stronger trapezoid")
    return f


def targets_paragraph(heldout: pd.DataFrame, adaptation: pd.DataFrame, figs: dict[str, dict]):
    """Markdown: whether ``best`` meets the targets on each real held-out set, and what adapting
    did (verdicts from the intervals; every number a key figure of :func:`key_figures`)."""
    from visnav.experiments._report import paragraph

    words: dict[str, str] = {}
    bits = []
    for s, r in heldout.iterrows():
        words[f"t_{s}"] = "meets" if r["meets_iou_target"] else "misses"
        words[f"m_{s}"] = "meets" if r["meets_margin_target"] else "misses"
        bits.append(f"on {s} (n = {{heldout_{s}_frames}}) `best` scores {{heldout_{s}_iou_best}} "
                    f"[{{heldout_{s}_best_lo95}}, {{heldout_{s}_best_hi95}}], so it **{{t_{s}}}** the "
                    f"{{target_iou_heldout}} target; `best` minus the stronger trapezoid is {{heldout_{s}_margin}}, "
                    f"so it **{{m_{s}}}** the {{target_margin_heldout}} margin")
    ad = []
    for s, r in adaptation.iterrows():
        words[f"a_{s}"] = str(r["verdict"])
        ad.append(f"on {s}, {{adapt_{s}_iou_before}} before and {{adapt_{s}_iou_after}} after (change "
                  f"[{{adapt_{s}_change_lo95}}, {{adapt_{s}_change_hi95}}]: **{{a_{s}}}**)")
    text = "On the real held-out sets, " + "; ".join(bits) + "."
    if ad:
        text += " Adapting on one drive of a camera, scored on other frames of it: " + "; ".join(ad) + "."
    return paragraph(text, figs, **words)


def ablation_paragraph(ablation: pd.DataFrame, figs: dict[str, dict], base: str = "frames_77"):
    """Markdown: each variant of the ablation against ``base`` per held-out sequence; a
    variant is called higher or lower only where the two 95 % intervals do not overlap, else
    not distinguishable (every number a key figure of :func:`key_figures`)."""
    from visnav.experiments._report import paragraph

    ref = ablation[ablation["variant"] == base].set_index("held_out_sequence")
    words: dict[str, str] = {}
    bits = []
    for variant, g in ablation[ablation["variant"] != base].groupby("variant", sort=False):
        for _, r in g.iterrows():
            q = r["held_out_sequence"]
            b = ref.loc[q]
            key = f"w_{variant}_{q}"
            words[key] = ("higher" if r["best_lo95"] > b["best_hi95"] else
                          "lower" if r["best_hi95"] < b["best_lo95"] else "not distinguishable")
            bits.append(f"`{variant}` scores {{cnn_ablation_{variant}_{q}_iou_best}} on {q} against "
                        f"{{cnn_ablation_{base}_{q}_iou_best}} (**{{{key}}}**)")
    if not bits:
        return paragraph("", figs)
    return paragraph(f"On the cross-sequence check, against `{base}`: " + "; ".join(bits) + ".", figs, **words)


def write_record(table: pd.DataFrame, path: str | Path) -> Path:
    """Write a record CSV atomically."""
    from visnav._io import write_text

    return write_text(path, table.to_csv(index=False, float_format="%.6f"))


def load_record(path: str | Path) -> pd.DataFrame:
    """Read a record written by :func:`write_record` (one-line error when it is missing)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"record {p} does not exist; write it with python -m visnav.experiments.road_study")
    return pd.read_csv(p)


def _folds(folder: str | Path) -> dict[str, segment.RoadNet]:
    from visnav.experiments.path_detection import TRAIN_CAMVID_SEQUENCES, cnn_fold_path

    return {q: segment.RoadNet.load(cnn_fold_path(q, folder)) for q in TRAIN_CAMVID_SEQUENCES}


def _main(argv: list[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python -m visnav.experiments.road_study")
    sub = p.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("ablation", help="score fold networks of each variant on the cross-sequence check")
    a.add_argument("--variant", nargs=2, action="append", metavar=("NAME", "DIR"), required=True,
                   help="a variant's name and the folder holding its road_cnn_without_<sequence>.npz")
    a.add_argument("--out", default=str(ABLATION_RECORD))
    d = sub.add_parser("adaptation", help="adapt on KITTI and on a rendered drive; score before / after")
    d.add_argument("--out", default=str(ADAPTATION_RECORD))
    f = sub.add_parser("adapt-folds", help="adapt each fold network of a folder on the KITTI odometry drive "
                                           "(replaying no frame of its held-out sequence)")
    f.add_argument("source", help="folder holding road_cnn_without_<sequence>.npz")
    f.add_argument("out", help="folder to write the adapted fold networks into")
    sub.add_parser("heldout", help="print the held-out table of the shipped network")
    args = p.parse_args(argv)
    if args.cmd == "adapt-folds":
        from visnav.experiments import road_adapt
        from visnav.experiments.path_detection import cnn_fold_path

        frames, poses, cam = road_adapt.kitti_drive()
        for q, net in _folds(args.source).items():
            adapted = road_adapt.adapt_road_net(frames, poses, cam, net=net, without=(f"camvid_{q}",))
            adapted.save(cnn_fold_path(q, args.out))
            print(f"{q}: adapted on {adapted.info['labelled_frames']} KITTI frames -> {cnn_fold_path(q, args.out)}")
        return 0
    with pd.option_context("display.width", 220, "display.max_columns", 40):
        if args.cmd == "ablation":
            t = cross_sequence_table({name: _folds(folder) for name, folder in args.variant})
            write_record(t, args.out)
            print(t.to_string())
        elif args.cmd == "adaptation":
            from visnav.experiments import road_adapt

            t = pd.concat([road_adapt.kitti_adaptation()[0], road_adapt.synthetic_adaptation()[0]])
            write_record(t, args.out)
            print(adaptation_summary(t).to_string())
        else:
            print(heldout_table().to_string())
    return 0


if __name__ == "__main__":
    sys.exit(_main())
