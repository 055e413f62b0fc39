"""Trav_θ on simulated sites: record, ingest, oracle-label, train, evaluate on unseen sites.

Run by hand (the numbers of issue 6's "must show")::

    .venv/bin/python benchmarks/eval_trav_sim.py --work /tmp/travsim \\
        --train 31-38 --val 39,40,45,46 --test 41-44 --size 30x30 --minutes 3 --epochs 10

Every site is recorded with ``topomap sim record`` (expert drive, three cameras), ingested into
one store, labelled by the simulator's oracle (``topomap sim label``, annotator ``oracle``), then
``topomap train trav`` fits Trav_θ with the small backbone on the training sites (the threshold
that keeps the validation sites' FP rate at or below 5 % is recorded in the checkpoint) and
``topomap eval trav`` scores the test sites, which share no site with training or validation.
Prints edge-level accuracy, F1 and FP rate per test site and pooled over them. Steps already
done in WORK (a recording, a map in the store, a checkpoint) are reused, so a rerun only
repeats what is missing; ``--fresh-model`` retrains. ``--dense-train`` adds training sites
recorded with ``--obstacle-scale`` times the trees, logs and rocks (more untraversable edges);
``--backbone-weights`` trains from another small-backbone file than the shipped one.
``--dense-val`` and ``--dense-test`` add such dense sites to the validation sites (so the
threshold is set on hundreds of untraversable edges) and to the report (pooled apart as "dense
test" and with ``--test`` as "all test"). ``--goal-pooling`` (default) and ``--flat-features``
choose the head (``topomap train trav``'s ``--trav.has-goal-pooling`` and
``--trav.has-flat-features``).

Measured 2026-12-15 on the 2-core CPU (load 6-8 from other jobs), reusing /tmp/simeval2
(sites 31-47 at 30x30 m, 3 min each; train 31-38, val 39,40,45,46, test 41-44; 10 epochs;
1,954 test edges). "thr" is the validation threshold for FP <= 5 %; the target is accuracy
>= 90 % and FP <= 5 % pooled over the test sites. The store's labels changed during these runs
(commit edd9ef1, image-level oracle verdicts, store schema 0002): the first three rows were
scored against 182 untraversable test edges, the last three against 192 (``pre1-dense``
re-scored with ``topomap eval trav`` on the same checkpoint):

================================================  ===========  ===========  ===============
run (``--run``; options)                          thr acc/FP   0.5 acc/FP   s41-s44 acc@0.5
================================================  ===========  ===========  ===============
random frozen backbone (before, ``run3``)         16.2 / 1.1   90.2 / 42.3
``pre1``: pre-trained, frozen                     17.1 / 0.0   74.3 / 13.2  69, 77, 80, 69
``pre1-ft``: pre-trained, fine-tuned             15.6 / 0.5   76.6 / 22.5  69, 81, 79, 75
(``--no-freeze-backbone``)
``pre1-dense``: pre-trained, frozen,              22.9 / 2.7   89.4 / 23.1  89, 88, 95, 85
``--dense-train 48-55 --obstacle-scale 2.5``
``pre1-dense`` re-scored (192 untraversable)      23.4 / 2.6   89.5 / 24.0  89, 88, 95, 84
``rand-dense``: as ``pre1-dense`` but from the    20.1 / 1.6   91.7 / 31.8  91, 91, 97, 88
seeded random init (``--backbone-weights``)
``pre1-dense12``: pre-trained, frozen,            12.9 / 1.6   91.5 / 26.6  91, 91, 96, 87
``--dense-train 48-59`` (986 untrav. samples)
================================================  ===========  ===========  ===============

F1 at 0.5, ``pre1-dense`` re-scored: 94.2, 92.9, 97.5, 89.6 % (pooled 94.0 %); FP 36.4, 29.0,
21.1, 18.0 %. The dense sites add 397 untraversable edges (590 untraversable of 10,523 training
samples, against 166 of 5,230). Pre-training lowers the FP rate at 0.5 by about a quarter
(24.0 against 31.8 % with the same data) but the target is still missed: the validation sites
hold only 44-46 untraversable edges, and the FP <= 5 % threshold sits where most edges are
called untraversable; four more dense sites (``pre1-dense12``) raised accuracy at 0.5 but not
the FP rate, and its best validation epoch was the third. Commands::

    .venv/bin/python benchmarks/eval_trav_sim.py --work /tmp/simeval2 --run pre1
    .venv/bin/python benchmarks/eval_trav_sim.py --work /tmp/simeval2 --run pre1-ft \\
        --no-freeze-backbone
    .venv/bin/python benchmarks/eval_trav_sim.py --work /tmp/simeval2 --run pre1-dense \\
        --dense-train 48-55 --obstacle-scale 2.5
    .venv/bin/python benchmarks/eval_trav_sim.py --work /tmp/simeval2 --run rand-dense \\
        --dense-train 48-55 --obstacle-scale 2.5 --backbone-weights RANDOM.safetensors
    (RANDOM: ``save_small_encoder(SmallEncoder(64), RANDOM)``, the seeded random init)
    .venv/bin/python benchmarks/eval_trav_sim.py --work /tmp/simeval2 --run pre1-dense12 \\
        --dense-train 48-59 --obstacle-scale 2.5

Two faults in the scoring behind the table above, fixed 2026-12-15 (``models/trav``): the
training loop's validation merged the edges of different maps that share an edge index (so the
"thr" threshold and the chosen epoch came from merged edges: the four validation sites counted
617 edges with 46 untraversable, where they hold 1,660 with 93), and an edge's label was its
last sample's image-level label instead of Definition 2's "traversable if any image is" (10 of
192 test edges wrongly untraversable; 182 now). The rows above are left as measured; ``topomap
eval trav`` scored each map on its own, so their 0.5 columns hold up to the label fault
(``pre1-dense`` at 0.5 with the fixed labels: 89.4 / 23.1, 182 untraversable), but their
thresholds do not.

Fixed protocol, 2026-12-15, same store: train 31-38 + dense 48-59 (12,957 samples, 986
untraversable); validation 39,40,45,46 + dense 60-63 (3,340 edges, 291 untraversable); test
41-44 (1,954 edges, 182 untraversable) and dense test 64-67 (1,681 edges, 237 untraversable;
dense = ``--obstacle-scale 2.5``); frozen pre-trained small backbone, 10 epochs, checkpoint =
best validation accuracy at its FP <= 5 % threshold. acc / FP in %, edge level (Definition 2),
pooled over the sites of each group:

=====================================  =====  ======  ===========  ===========  ===========
run                                    val    thr     test         dense test   all test
                                       AUC                         (64-67)      (3,635 edges)
=====================================  =====  ======  ===========  ===========  ===========
``base``: the paper's head (flat,      0.896  0.977   56.3 / 9.3   45.6 / 3.0   51.4 / 5.7
no pooling), at thr
``base`` at 0.5                                       92.7 / 30.8  86.6 / 19.0  89.8 / 24.1
``pool``: goal pooling, no flat        0.920  0.792   72.0 / 7.7   54.8 / 0.4   64.0 / 3.6
(``train trav`` default), at thr
``pool`` at 0.5                                       92.6 / 17.0  85.8 / 3.8   89.5 / 9.5
``pool-s1``: as ``pool``, ``--seed 1``  0.921  0.947   73.7 / 7.7   57.4 / 0.0   66.2 / 3.3
(stopped after 7 epochs, best 1), thr
``pool-s1`` at 0.5                                    94.6 / 21.4  89.8 / 10.1  92.4 / 15.0
=====================================  =====  ======  ===========  ===========  ===========

``pool`` per site at thr 0.792: s41 72.1 / 15.8, s42 65.6 / 4.8, s43 79.6 / 0.0, s44 70.3 / 9.3,
s64 56.6 / 1.7, s65 59.5 / 0.0, s66 53.2 / 0.0, s67 49.1 / 0.0; F1 pooled 81.9 (test), 64.3
(dense test), 74.6 (all). At 0.5: s41 94.7 / 31.6, s42 90.6 / 21.0, s43 97.2 / 0.0, s44 87.6 /
14.0, s64 85.8 / 5.0, s65 89.6 / 3.4, s66 88.3 / 4.9, s67 78.3 / 2.8; F1 95.8, 91.1, 93.8. The
two seeds differ by about 2 points at the threshold and pick different operating points at 0.5
(seed noise). ``runs/trav-final`` is ``pool`` (seed 0, the complete run; ``pool-s1``'s
validation score, 62.4 against 60.8 % at its threshold, is within that noise). **The target
(accuracy >= 90 % and FP <= 5 % at the validation threshold) is not met**: goal pooling cuts the
FP rate at 0.5 from 24.1 to 9.5 % at the same accuracy and raises accuracy at the validation
threshold from 51.4 to 64.0 %, but at FP <= 5 % it still calls about a third of the traversable
edges untraversable.

Where the errors are (``pool``, test 41-44; reasons from the site's ground truth, not committed
code): the 19 untraversable neighbour edges (visited to visited) and every untraversable edge
whose goal is safe but blocked or hidden in view are all caught at the threshold; all 14 false
positives are frontier edges whose frontier node lies on unsafe ground (on a slope over 20 deg,
in water, or within the robot's clearance of a trunk or rock, its height interpolated from
visited nodes), the case of 127 of the 163 untraversable frontier edges. On the validation sites
the edge AUC is 0.993 for neighbour edges and 0.858 for frontier edges, so the frontier goals
set the threshold. A threshold per edge kind chosen on validation (two thresholds, so not the
target's protocol) reaches 85.0 / 7.1 (test) and 81.2 / 3.6 (all test). A bigger lever than more
of these sites: tell the network whether the target is a frontier node (neighbour edges are
nearly solved).

The target kind, 2026-12-15, same protocol and store (``--target-kind``, now the default: the
MLP also reads whether the target is a frontier node; ``kind`` is ``pool`` plus that input):

=====================================  =====  ======  ===========  ===========  ===========
run                                    val    thr     test         dense test   all test
                                       AUC                         (64-67)      (3,635 edges)
=====================================  =====  ======  ===========  ===========  ===========
``kind`` at thr                        0.957  0.873   89.6 / 9.3   80.3 / 1.7   85.3 / 5.0
``kind`` at 0.5                                       95.1 / 18.1  90.8 / 11.8  93.1 / 14.6
``kind-r2``: ``--pool-radius 2`` (5x5)  0.959  0.746   89.2 / 7.7   79.3 / 0.8   84.6 / 3.8
``kindmore``: ``--dense-train          0.957  0.658   90.6 / 11.0  81.7 / 2.1   86.5 / 6.0
48-59,120-135`` (24,912 samples), thr
``kindall``: ``--train 31-38,136-143   0.967  0.812   90.2 / 9.3   83.8 / 3.8   87.2 / 6.2
--dense-train 48-59,120-135,144-151``
(35,759 samples, 2,930 untrav.), thr
``kindall`` at 0.5                                    94.0 / 17.0  90.7 / 11.8  92.5 / 14.1
=====================================  =====  ======  ===========  ===========  ===========

``runs/trav-final`` is ``kindall``: the best validation accuracy at the FP <= 5 % threshold
(85.8 %, against 81.7 for ``kind`` and 84.6 for ``kindmore``). Its test edges by target, at
thr: to visited nodes 98.3 / 8.5 (2,485 edges, 47 untraversable), to frontier nodes 63.4 / 5.9
(1,150 edges, 372 untraversable); F1 pooled 92.3 %. Its validation frontier-edge AUC rose to
0.899 with the added sites, the test one stayed 0.899. **The target is still not met**: on the
unseen sites the one validation threshold gives 87.2 % accuracy at 6.2 % FP (all test), 90.2 %
at 9.3 % on the four sites of ordinary density.

``kind`` by target (all test, at thr): edges to visited nodes 97.3 / 2.1 (2,485 edges), to
frontier nodes 59.4 / 5.4 (1,150 edges). Frontier-edge AUC (validation / test): ``pool`` 0.858
/ 0.901, ``kind`` 0.871 / 0.900, ``kind-r2`` 0.881 / 0.886, ``kindmore`` 0.872 / 0.897; seeds 1
and 2 of ``kind`` 0.870 / 0.889 and 0.865 / 0.887 (all test at their thresholds 83.7 / 5.0 and
82.3 / 4.3); a hidden width of 128 or 32 reduced channels changed none of it by more than that.
Neither a wider neighbourhood nor twice the dense training sites moves the frontier edges; a
linear probe for the backbone pre-training's "safe ground" target, fitted on its frozen tokens
(40 pre-training sites), scores them from the goal's patch alone at AUC 0.858 / 0.864 and adds
nothing to Trav_θ's score (logistic combination 0.874 / 0.900): at 224 px and 100 deg a patch
is 0.3-0.45 m wide 2-3 m away, about the depth a frontier node stands inside a hazard.

Commands (``base`` and later runs reuse ``pool``'s exported dataset when copied to
WORK/RUN/dataset; otherwise each run exports and caches its own)::

    .venv/bin/python benchmarks/eval_trav_sim.py --work /tmp/simeval2 --run pool \\
        --train 31-38 --dense-train 48-59 --val 39,40,45,46 --dense-val 60-63 \\
        --test 41-44 --dense-test 64-67 --epochs 10
    .venv/bin/python benchmarks/eval_trav_sim.py --work /tmp/simeval2 --run pool-s1 \\
        --train 31-38 --dense-train 48-59 --val 39,40,45,46 --dense-val 60-63 \\
        --test 41-44 --dense-test 64-67 --epochs 10 --seed 1
    (stopped by hand after epoch 6 for time, then ``topomap eval trav`` on its checkpoint)
    .venv/bin/python benchmarks/eval_trav_sim.py --work /tmp/simeval2 --run base \\
        --train 31-38 --dense-train 48-59 --val 39,40,45,46 --dense-val 60-63 \\
        --test 41-44 --dense-test 64-67 --epochs 10 --no-goal-pooling --flat-features
    .venv/bin/python benchmarks/eval_trav_sim.py --work /tmp/simeval2 --run kind \\
        --train 31-38 --dense-train 48-59 --val 39,40,45,46 --dense-val 60-63 \\
        --test 41-44 --dense-test 64-67 --epochs 10
    (``kind-r2``: the same with ``--pool-radius 2``; ``kindmore``: ``--dense-train
    48-59,120-135``; the seeds: ``topomap train trav-dataset`` on ``kind``'s dataset with
    ``--train.seed 1``/``2 --trav.freeze-backbone True``)
    .venv/bin/python benchmarks/eval_trav_sim.py --work /tmp/simeval2 --run kindall \\
        --train 31-38,136-143 --dense-train 48-59,120-135,144-151 --val 39,40,45,46 \\
        --dense-val 60-63 --test 41-44 --dense-test 64-67 --epochs 10
    (then copy config.json, stats.json and weights.safetensors of WORK/kindall to
    runs/trav-final; all runs above used the 64-wide backbone, ``data/backbones/small-sim``,
    the default until the deeper one below: to rerun them now add ``--backbone-weights
    data/backbones/small-sim.safetensors``)

A deeper small backbone, 2026-12-15, same store, sites, head and protocol as ``kindall``
(frozen; ``topomap train backbone --embed-dim 96 --stem-width 48 --fine-blocks 2 --blocks 4``:
two residual blocks on the 7 px grid and four on the 14 px one, 400k parameters against 87k,
1,150 against 1,970 images/s bf16): ``deep1`` pre-trained on the same 52 sites as the 64-wide
one, ``deep2`` on 172 (sites 5000-5179, 21,600 renderings; now the shipped
``data/backbones/small-sim-deep.safetensors`` and the default of ``train trav``):

=====================================  =====  ======  ===========  ===========  ===========
run                                    val    thr     test         dense test   all test
                                       AUC                         (64-67)      (3,635 edges)
=====================================  =====  ======  ===========  ===========  ===========
``kindall`` (64-wide backbone), thr    0.967  0.812   90.2 / 9.3   83.8 / 3.8   87.2 / 6.2
``deep1`` at thr                       0.972  0.746   91.7 / 8.2   87.6 / 2.5   89.8 / 5.0
``deep1`` at 0.5                                      94.6 / 11.5  92.6 / 6.8   93.6 / 8.8
``deep2`` at thr                       0.977  0.570   92.4 / 9.3   88.6 / 1.3   90.7 / 4.8
``deep2`` at 0.5                                      92.9 / 9.9   89.3 / 2.1   91.3 / 5.5
``deep2-s1`` (``--seed 1``) at thr     0.977  0.751                             91.3 / 6.0
``deep2-s2`` (``--seed 2``) at thr     0.975  0.631                             91.1 / 5.7
mean of the three seeds' scores, thr   0.979  0.615                             91.4 / 5.0
=====================================  =====  ======  ===========  ===========  ===========

Frontier-edge AUC (validation / test): ``kindall`` 0.899 / 0.899, ``deep1`` 0.914 / 0.923,
``deep2`` 0.928 / 0.927 (seeds 1, 2: 0.931 / 0.929, 0.924 / 0.930); edges to visited nodes
0.999 / 0.997 throughout. The finer backbone is what moved the frontier edges that no head,
neighbourhood or amount of Trav_θ data moved. ``deep2`` meets the target pooled over the eight
unseen sites (90.7 % accuracy, 20 of 419 untraversable edges passed: 4.8 %; F1 94.5 %), but
not on the ordinary-density sites alone (9.3 % FP: 17 of 182, against 3 of 237 on the dense
ones), and seeds 1 and 2 of the same head pass 25 and 24 (6.0, 5.7 %): with 419 untraversable
test edges one edge is 0.24 points of FP rate, and the seeds' spread is about 1 point. The
three seeds' mean score passes 21 (5.0 %) at 91.4 % accuracy. Commands::

    .venv/bin/topomap sim backbone-data --sites 5000-5179 --out /tmp/bb180
    .venv/bin/topomap train backbone --data /tmp/bb180 --out DEEP2.safetensors \
        --embed-dim 96 --stem-width 48 --fine-blocks 2 --blocks 4 --epochs 8
    .venv/bin/python benchmarks/eval_trav_sim.py --work /tmp/simeval2 --run deep2 \
        --train 31-38,136-143 --dense-train 48-59,120-135,144-151 --val 39,40,45,46 \
        --dense-val 60-63 --test 41-44 --dense-test 64-67 --epochs 10 \
        --backbone-weights DEEP2.safetensors
    (``deep1``: ``--data`` the 60 sites 5000-5059 and ``--epochs 12``; the seeds: ``topomap
    train trav-dataset --dataset /tmp/simeval2/deep2/dataset --backbone small --weights
    DEEP2.safetensors --trav.freeze-backbone True --train.epochs 10 --train.seed 1``)
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from sim_steps import REPO, TOPOMAP, parse_sites, run_step

HEAD_SWITCHES = (
    ("goal-pooling", True, "features at the goal and along its route"),
    ("flat-features", False, "the paper's flattened per-patch features as well"),
    ("target-kind", True, "tell the network whether the target is a frontier node"),
)
"""The head's on/off options: (flag, default, meaning); ``topomap train trav`` spells flag F
``--trav.has-F`` / ``--trav.no-has-F``."""


def prepare_site(
    work: Path,
    db: Path,
    site: int,
    size: str,
    minutes: float,
    robot: Path,
    obstacle_scale: float = 1.0,
) -> None:
    """Record, ingest and oracle-label one site (skipping the steps already done)."""
    name = f"s{site}"
    scale_suffix = "" if obstacle_scale == 1.0 else f"-o{obstacle_scale:g}"
    bag = work / f"{name}.mcap"
    labelled = work / f"{name}.labels.json"
    if labelled.is_file():
        return
    print(f"site {site} ({size} m, {minutes} min, obstacles x{obstacle_scale:g})", flush=True)
    if not (work / f"{name}.mcap.sim.json").is_file():
        shutil.rmtree(bag, ignore_errors=True)
        run_step(
            [
                *TOPOMAP,
                "-q",
                "sim",
                "record",
                "--site",
                str(site),
                "--size",
                size,
                "--minutes",
                str(minutes),
                "--out",
                str(bag),
                "--seed",
                str(site),
                "--robot",
                str(robot),
                "--no-picture",
                "--obstacle-scale",
                str(obstacle_scale),
            ],
            work / f"{name}.record.log",
        )
    ingested = work / f"{name}.ingest.log"
    if not ingested.is_file():
        run_step(
            [
                *TOPOMAP,
                "-q",
                "ingest",
                str(bag),
                "--db",
                str(db),
                "--robot",
                str(robot),
                "--site",
                f"sim-{site}-{size}{scale_suffix}",
                "--map",
                name,
            ],
            work / f"{name}.ingest.tmp",
        )
        (work / f"{name}.ingest.tmp").replace(ingested)
    out = run_step(
        [*TOPOMAP, "-q", "sim", "label", "--db", str(db), "--map", name, "--json"],
        work / f"{name}.label.log",
    )
    labelled.write_text(out)


def _pooled(per_map: list[dict[str, Any]]) -> dict[str, float]:
    """Edge-level metrics over all test sites: their confusion matrices summed."""
    tn = fp = fn = tp = 0
    for result in per_map:
        (a, b), (c, d) = result["confusion"]
        tn, fp, fn, tp = tn + int(a), fp + int(b), fn + int(c), tp + int(d)
    n = tn + fp + fn + tp
    return {
        "n": n,
        "accuracy": (tp + tn) / n if n else 0.0,
        "f1": 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else 0.0,
        "fp_rate": fp / (fp + tn) if fp + tn else 0.0,
        "negatives": tn + fp,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=Path("/tmp/travsim"))
    parser.add_argument("--train", default="31-38", help="training sites, e.g. 31-40")
    parser.add_argument("--val", default="39,40,45,46", help="validation sites (threshold, epoch)")
    parser.add_argument("--test", default="41-44", help="unseen test sites")
    parser.add_argument(
        "--dense-train", default="", help="extra training sites with --obstacle-scale, e.g. 48-55"
    )
    parser.add_argument(
        "--dense-val", default="", help="extra validation sites with --obstacle-scale, e.g. 60-63"
    )
    parser.add_argument(
        "--dense-test",
        default="",
        help="extra test sites with --obstacle-scale, reported apart and with --test, e.g. 64-67",
    )
    parser.add_argument(
        "--obstacle-scale", type=float, default=2.5, help="obstacle density of the dense sites"
    )
    for flag, default, meaning in HEAD_SWITCHES:
        parser.add_argument(
            f"--{flag}",
            action=argparse.BooleanOptionalAction,
            default=default,
            help=f"{meaning} (train trav --trav.has-{flag})",
        )
    parser.add_argument(
        "--pool-radius", type=int, default=1, help="goal pooling's neighbourhood radius (1: 3 x 3)"
    )
    parser.add_argument("--seed", type=int, default=0, help="training seed")
    parser.add_argument("--size", default="30x30", help="site size in metres")
    parser.add_argument("--minutes", type=float, default=3.0, help="simulated drive per site")
    parser.add_argument("--robot", type=Path, default=REPO / "data/robots/sim-husky.yaml")
    parser.add_argument("--epochs", type=int, default=10)
    parser.add_argument("--freeze-backbone", action=argparse.BooleanOptionalAction, default=True)
    parser.add_argument(
        "--backbone-weights",
        type=Path,
        default=None,
        help="small-backbone weights file (default: the shipped small-sim-deep)",
    )
    parser.add_argument("--run", default="run", help="checkpoint folder name inside WORK")
    parser.add_argument("--fresh-model", action="store_true", help="retrain from scratch")
    args = parser.parse_args()
    work: Path = args.work
    work.mkdir(parents=True, exist_ok=True)
    db = work / "sim.sqlite"
    train, val, test = parse_sites(args.train), parse_sites(args.val), parse_sites(args.test)
    dense = parse_sites(args.dense_train)
    dense_val, dense_test = parse_sites(args.dense_val), parse_sites(args.dense_test)
    fitted = set(train) | set(val) | set(dense) | set(dense_val)
    overlap = fitted & (set(test) | set(dense_test))
    if overlap:
        sys.exit(f"test sites {sorted(overlap)} are also training or validation sites")
    if set(dense) & (set(train) | set(val) | set(dense_val)):
        sys.exit("--dense-train sites must differ from the validation and --train sites")
    began = time.perf_counter()
    for site in train + val + test:
        prepare_site(work, db, site, args.size, args.minutes, args.robot)
    for site in dense + dense_val + dense_test:
        prepare_site(work, db, site, args.size, args.minutes, args.robot, args.obstacle_scale)
    train, val = train + dense, val + dense_val
    run = work / args.run
    if args.fresh_model:
        shutil.rmtree(run, ignore_errors=True)
    train_args = [
        *TOPOMAP, "train", "trav", "--db", str(db), "--out", str(run),
        "--maps", ",".join(f"s{s}" for s in train),
        "--val-maps", ",".join(f"s{s}" for s in val),
        "--annotators", "oracle", "--backbone", "small", "--train.epochs", str(args.epochs),
        "--trav.freeze-backbone", str(bool(args.freeze_backbone)),
        *(
            f"--trav.{'' if getattr(args, flag.replace('-', '_')) else 'no-'}has-{flag}"
            for flag, _, _ in HEAD_SWITCHES
        ),
        "--trav.pool-radius", str(args.pool_radius),
        "--train.seed", str(args.seed),
    ]  # fmt: skip
    if args.backbone_weights is not None:
        train_args += ["--weights", str(args.backbone_weights)]
    print("training", flush=True)
    run_step(train_args, work / f"{args.run}.train.log")
    stats = json.loads((run / "stats.json").read_text())
    balance = stats["data"]["balance"]
    best = stats.get("best") or {}
    print(f"\nsamples (images x goals): {json.dumps(balance)}")
    print(
        f"best epoch {stats['best_epoch']}, threshold {stats['threshold']:.4f} (FP <= 5 % on "
        f"validation sites {','.join(map(str, val))}: "
        f"{json.dumps(best.get('val_edge_at_threshold'))}; AUC {best.get('val_edge_auc')})"
    )
    results: dict[str, object] = {"stats_best": best}
    groups = {"test": test, "dense test": dense_test, "all test": test + dense_test}
    for name, threshold in (("validation FP<=5 % threshold", None), ("threshold 0.5", 0.5)):
        eval_args = [
            *TOPOMAP, "eval", "trav", "--db", str(db), "--model", str(run),
            "--maps", ",".join(f"s{s}" for s in test + dense_test), "--annotators", "oracle",
            "--json",
        ]  # fmt: skip
        if threshold is not None:
            eval_args += ["--threshold", str(threshold), "--out", str(run / "eval-0.5")]
        out = run_step(eval_args, work / f"{args.run}.eval.log")
        per_map = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
        print(f"\nat the {name}:")
        print(f"{'site':>10} {'edges':>6} {'untrav':>6} {'acc':>7} {'F1':>7} {'FP rate':>8}")
        for result in per_map:
            (tn, fp), _ = result["confusion"]
            print(
                f"{result['map']:>10} {result['n']:>6} {tn + fp:>6} {result['accuracy']:>7.1%} "
                f"{result['f1']:>7.1%} {result['fp_rate']:>8.1%}"
            )
        summary: dict[str, object] = {"per_map": per_map}
        for group, sites in groups.items():
            if not sites or (group == "all test" and not (test and dense_test)):
                continue
            names = {f"s{s}" for s in sites}
            pooled = _pooled([r for r in per_map if r["map"] in names])
            met = pooled["accuracy"] >= 0.90 and pooled["fp_rate"] <= 0.05
            print(
                f"{group:>10} {pooled['n']:>6} {pooled['negatives']:>6} "
                f"{pooled['accuracy']:>7.1%} {pooled['f1']:>7.1%} {pooled['fp_rate']:>8.1%}  "
                f"targets (acc >= 90 %, FP <= 5 %) {'met' if met else 'NOT met'}"
            )
            summary[group] = pooled
        results[name] = summary
    (run / "sim_result.json").write_text(json.dumps(results, indent=2))
    print(f"total {time.perf_counter() - began:.0f} s")


if __name__ == "__main__":
    main()
