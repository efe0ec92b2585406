"""The outputs of a diagnostics run: the markdown tables and settings, the CSV and the plot."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from omegaconf import DictConfig

__all__ = ["OUT_NAME", "HEADER", "FAMILY_COLORS", "markdown_table", "snapshot_text", "settings_text", "write_csv", "plot"]

#: the outputs' file name, before ``.md``, ``.csv`` and ``.png``
OUT_NAME = "gradient_variance"
#: the columns of a snapshot's table
HEADER = ("choice", "total variance", "variance / total return's", "noise / signal", "cosine to reference", "norm of mean grad")


def markdown_table(result: dict) -> str:
    """A snapshot's table in markdown (see :data:`HEADER` for the columns).

    Example:
        >>> from pg_modules.app.diagnostics.weights import CHOICES
        >>> row = {"choice": CHOICES[0], "total_variance": 2.0, "relative_variance": 1.0, "noise_to_signal": 0.5,
        ...        "cosine": 0.99, "mean_norm": 2.0}
        >>> print(markdown_table({"rows": [row]}).splitlines()[-1])
        | total return G (gamma 1) | 2 | 1 | 0.5 | 0.990 | 2 |
    """
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "|".join(["---"] + ["---:"] * (len(HEADER) - 1)) + "|"]
    for s in result["rows"]:
        lines.append(
            f"| {s['choice'].label} | {s['total_variance']:.4g} | {s['relative_variance']:.3g} | "
            f"{s['noise_to_signal']:.3g} | {s['cosine']:.3f} | {s['mean_norm']:.4g} |"
        )
    return "\n".join(lines)


def snapshot_text(name: str, result: dict) -> str:
    """A snapshot's section of ``gradient_variance.md``: what was collected and fitted, and its table."""
    info = result["info"]
    t = info["timings"]
    critic_part = f", {info['critic_episodes']} for V(s)" if info["critic_episodes"] else ""
    return "\n".join(
        [
            f"## {name}",
            "",
            f"{info['episodes']} episodes collected ({info['batch_episodes']} in the batches, {info['reference_episodes']} "
            f"for the reference{critic_part}; {info['steps']} steps, mean length {info['mean_length']:.1f}), mean return "
            f"{info['mean_return']:.1f} over the batches; {info['parameters']} actor parameters; gamma {info['gamma']:g}; "
            f"V(s): {info['critic']}, R^2 {info['critic_r2']:.3f} on held-out discounted returns. "
            f"Reference |g| {info['reference_norm']:.4g}, relative standard error {info['reference_rse']:.3f}, "
            f"cosine between its two halves {info['reference_split_cosine']:.3f}. "
            f"Collection {t['collect_s']:.1f} s, critic {t['critic_s']:.1f} s, gradients {t['gradients_s']:.1f} s.",
            "",
            markdown_table(result),
            "",
            "",
        ]
    )


def settings_text(cfg: DictConfig, checkpoint: str | None, elapsed: float) -> str:
    """The head of ``gradient_variance.md``: the command, and what the statistics are."""
    d = cfg.diagnostics
    return "\n".join(
        [
            f"# Policy-gradient variance: {cfg.env.id}",
            "",
            f"`python -m pg_modules.app.diagnostics env={cfg.env.name}"
            + (f" diagnostics.checkpoint={checkpoint}" if checkpoint else "")
            + f"` (seed {cfg.seed}, network {cfg.network.name}, head {cfg.head.name}; {elapsed:.0f} s).",
            "",
            f"Each choice weights `grad log pi(a_t|s_t)` by its `w_t`; a batch gradient is "
            f"`sum_t grad log pi(a_t|s_t) w_t / {d.episodes_per_batch}` over {d.episodes_per_batch} whole episodes, and "
            f"the statistics are over {d.batches} independent batches of the same fixed policy: total variance = "
            "trace of the covariance of the batch gradient (correction 1); noise / signal = total variance / |mean|^2 "
            "(free of the weights' scale, which discounting shrinks); cosine = between the mean batch gradient and the "
            f"reference gradient, the mean undiscounted reward-to-go estimate over {d.reference_episodes} separate "
            "episodes, unbiased for the gradient of the undiscounted return E[sum_t r_t] (total return and reward-to-go "
            "are unbiased for it too; discounting, the batch-mean baseline and bootstrapping from a learned V are not). "
            "Every estimate also has noise: a cosine below 1 is partly noise, of the reference (the cosine between its "
            f"two halves shows how much) and of the mean (relative standard error sqrt(noise / signal / {d.batches})). "
            "The discounted choices use gamma and V(s), a V critic "
            "regressed on discounted Monte-Carlo returns; the advantages come from `pg_modules.advantages.functional`.",
            "",
            "",
        ]
    )


def write_csv(path: Path, results: dict) -> None:
    """``gradient_variance.csv``: a row per snapshot and choice."""
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(
            [
                "snapshot",
                "choice",
                "label",
                "total_variance",
                "relative_variance",
                "noise_to_signal",
                "cosine",
                "mean_norm",
                "unbiased",
            ]
        )
        for name, result in results.items():
            for s in result["rows"]:
                c = s["choice"]
                writer.writerow(
                    [
                        name,
                        c.key,
                        c.label,
                        s["total_variance"],
                        s["relative_variance"],
                        s["noise_to_signal"],
                        s["cosine"],
                        s["mean_norm"],
                        c.unbiased,
                    ]
                )


#: the bar colours of the choices' families
FAMILY_COLORS = {"mc": "tab:blue", "baseline": "tab:green", "bootstrap": "tab:orange"}


def plot(path: Path, results: dict, title: str) -> None:
    """``gradient_variance.png``: per snapshot, log-scale variance bars and cosine bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch
    from matplotlib.ticker import MaxNLocator

    fig, axes = plt.subplots(
        len(results), 2, figsize=(12, 0.45 * len(next(iter(results.values()))["rows"]) * len(results) + 1.5), squeeze=False
    )
    for (name, result), (ax_var, ax_cos) in zip(results.items(), axes, strict=True):
        rows = result["rows"]
        labels = [s["choice"].label for s in rows]
        colors = [FAMILY_COLORS[s["choice"].family] for s in rows]
        y = range(len(rows))
        variances = [s["total_variance"] for s in rows]
        ax_var.barh(y, variances, color=colors)
        ax_var.set_xscale("log")
        positive = [v for v in variances if v > 0]
        if positive:  # bars from a decade below the smallest, room for the labels right of the largest
            ax_var.set_xlim(min(positive) / 10, max(positive) * 8)
        ax_var.set_yticks(list(y), labels)
        ax_var.invert_yaxis()
        ax_var.set_xlabel("trace of the covariance of the batch gradient (log scale)")
        for i, s in enumerate(rows):
            ax_var.text(s["total_variance"], i, f" x{s['relative_variance']:.2g}", va="center", fontsize=8)
        info = result["info"]
        # zoomed on the cosines (they sit near 1); the dashed line: the reference halves' cosine, a noise level
        low = min([s["cosine"] for s in rows] + [info["reference_split_cosine"]])
        left = max(-1.0, math.floor((low - 0.25 * (1 - low) - 1e-3) * 100) / 100)
        ax_cos.barh(y, [s["cosine"] - left for s in rows], left=left, color=colors)
        ax_cos.set_yticks(list(y), [""] * len(rows))
        ax_cos.invert_yaxis()
        ax_cos.set_xlim(left, 1.0 + 0.12 * (1.0 - left))
        ax_cos.axvline(1.0, color="black", lw=0.8)
        ax_cos.axvline(info["reference_split_cosine"], color="gray", ls="--", lw=1.0)
        ax_cos.xaxis.set_major_locator(MaxNLocator(5))
        ax_cos.set_xlabel("cosine (axis zoomed); dashed: the reference halves' cosine")
        ax_var.set_title(f"{name}\ntotal variance (x: relative to the total return's)", fontsize=10)
        ax_cos.set_title("\ncosine of the mean gradient to the reference", fontsize=10)
        for i, s in enumerate(rows):
            ax_cos.text(max(s["cosine"], left), i, f" {s['cosine']:.3f}", va="center", fontsize=8)
        for ax in (ax_var, ax_cos):
            ax.grid(axis="x", alpha=0.3)
    handles = [
        Patch(color=c, label=f)
        for f, c in (
            ("Monte-Carlo return", FAMILY_COLORS["mc"]),
            ("return - baseline", FAMILY_COLORS["baseline"]),
            ("bootstrapped from V", FAMILY_COLORS["bootstrap"]),
        )
    ]
    fig.legend(handles=handles, loc="lower center", ncol=3, frameon=False)
    fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    fig.savefig(path, dpi=100)
    plt.close(fig)
