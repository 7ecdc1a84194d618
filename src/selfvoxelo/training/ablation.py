"""The paper's ablation (Table 3) and epsilon sweep (Fig. 3c) on any data, within a time budget.

Every variant trains the same config for the same `minutes` from the same seed, differing only
in its loss switches; each is then run as odometry on the training and the test sequences and
scored with the KITTI metric. Writes `OUT/table.md`, `OUT/results.json`, `OUT/epsilon.png` and
one training run per variant under `OUT/runs/`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import atomic
from ..config import Config
from ..datasets import open_dataset
from ..evaluation import metrics_json
from ..odometry.method import Runtime
from ..odometry.network import NetworkOdometry
from ..odometry.pipeline import OdometryPipeline, parse_frames
from ..odometry.results import sequence_score
from ..threads import ThreadPolicy
from .trainer import Trainer

# Table 3's columns: name -> loss switches. L_sr alone has no confidence: nothing would keep the
# confidences from the trivial all-zero answer without L_ra's -log M.
VARIANTS: dict[str, dict] = {
    "L_sr": dict(range_alignment=False, transformation_residual=False, flow_supervision=False, confidence=False),
    "L_sr, L_ra": dict(transformation_residual=False, flow_supervision=False),
    "L_sr, L_ra, L_tr": dict(flow_supervision=False),
    "L_sr, L_ra, L_tr, L_fs, w/o conf.": dict(confidence=False),
    "L_eu, L_ra, L_tr, L_fs": dict(euclidean=True),
    "L_sr, L_ra, L_tr, L_fs": dict(),
}
EPSILONS = (0.0, 0.1, 0.5, 1.0)


def variant_config(base: Config, name: str, switches: dict) -> Config:
    loss = base.loss.model_copy(update=switches)
    return base.model_copy(update={"loss": loss, "name": f"{base.name} [{name}]"})


def folder_name(name: str) -> str:
    return name.replace("L_", "").replace(", ", "+").replace(" ", "_").replace(".", "").replace("/", "")


def evaluate_checkpoint(model, data, sequences: list[str], frames: str | None, device: str) -> dict:
    """Metrics JSON of the network on the sequences: per sequence, and `all` pooling their segments."""
    scores = []
    for name in sequences:
        seq = open_dataset(data, name)
        result = OdometryPipeline(
            seq,
            NetworkOdometry(net=model, runtime=Runtime(device=device)),
            parse_frames(frames, len(seq)),
            progress=False,
        ).run()
        scored = sequence_score(result)
        if scored is not None:
            scores.append(scored)
    return metrics_json(scores)


def run_ablation(
    base: Config,
    data: str | Path,
    train: list[str],
    test: list[str],
    out: str | Path,
    minutes: float | None,
    epsilons=EPSILONS,
    device: str = "cpu",
    eval_frames: str | None = None,
    progress: bool = True,
    max_steps: int | None = None,
    variants=tuple(VARIANTS),
    thread_policy: ThreadPolicy | None = None,
) -> dict:
    """Train and score each variant in turn; `max_steps` (if given) fixes every variant's length instead."""
    out = Path(out)
    full = "L_sr, L_ra, L_tr, L_fs"
    runs = {name: (variant_config(base, name, VARIANTS[name]), f"variants/{folder_name(name)}") for name in variants}
    for eps in epsilons:
        runs[f"epsilon={eps:g}"] = (variant_config(base, f"epsilon={eps:g}", {"epsilon": eps}), f"epsilon/{eps:g}")
    results = {}
    for name, (config, folder) in runs.items():
        if name.startswith("epsilon=") and config.loss == base.loss and full in results:
            results[name] = results[full]  # the config's own epsilon is the full loss, already trained
            continue
        trainer = Trainer(
            config,
            data,
            train,
            out / "runs" / folder,
            max_steps=max_steps,
            minutes=minutes,
            device=device,
            progress=progress,
            thread_policy=thread_policy,
        )
        summary = trainer.run()
        model = trainer.model.net
        results[name] = {
            "steps": summary.steps,
            "minutes": summary.elapsed_s / 60,
            "train": evaluate_checkpoint(model, data, train, eval_frames, device),
            "test": evaluate_checkpoint(model, data, test, eval_frames, device),
        }
        atomic.write_json(out / "results.json", results)  # after each variant: nothing is lost
    atomic.write_text(out / "table.md", format_ablation(results, minutes, max_steps))
    plot_epsilon(out / "epsilon.png", {k: v for k, v in results.items() if k.startswith("epsilon=")})
    return results


def _cell(value: float) -> str:
    return "-" if not np.isfinite(value) else f"{value:.2f}"


def format_ablation(results: dict, minutes: float | None, max_steps: int | None = None) -> str:
    variants = [k for k in results if not k.startswith("epsilon=")]
    budget = f"{max_steps} steps" if max_steps else f"{minutes:g} min"
    lines = [
        f"## Ablation (paper Table 3 layout; each variant trained {budget} from the same seed)",
        "",
        "| | " + " | ".join(f"{v} train | {v} test" for v in variants) + " |",
        "|---|" + "---|" * (2 * len(variants)),
    ]
    for metric, label in (("t_rel", "Avg. t_rel (%)"), ("r_rel", "Avg. r_rel (deg/100 m)")):
        cells = [
            f"{_cell(results[v]['train']['all'][metric])} | {_cell(results[v]['test']['all'][metric])}"
            for v in variants
        ]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", "| steps | " + " | ".join(f"{results[v]['steps']} | " for v in variants) + "|", ""]
    eps = [k for k in results if k.startswith("epsilon=")]
    if eps:
        lines += [
            "## Epsilon (paper Fig. 3c): full loss, test sequences",
            "",
            "| epsilon | t_rel | r_rel |",
            "|---|---|---|",
        ]
        lines += [
            f"| {k.split('=')[1]} | {_cell(results[k]['test']['all']['t_rel'])} "
            f"| {_cell(results[k]['test']['all']['r_rel'])} |"
            for k in eps
        ]
        lines.append("")
    return "\n".join(lines)


def plot_epsilon(path: Path, results: dict) -> None:
    if not results:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    eps = [float(k.split("=")[1]) for k in results]
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
    for axis, metric, label in ((ax[0], "t_rel", "t_rel [%]"), (ax[1], "r_rel", "r_rel [deg/100 m]")):
        axis.plot(eps, [r["test"]["all"][metric] for r in results.values()], "o-", label="test")
        axis.plot(eps, [r["train"]["all"][metric] for r in results.values()], "s--", label="train")
        axis.set_xlabel("epsilon (Eq. 8)")
        axis.set_ylabel(label)
        axis.grid(alpha=0.3)
        axis.legend()
    fig.tight_layout()
    atomic.write_with(path, lambda tmp: fig.savefig(tmp, format="png", dpi=120))
    plt.close(fig)
