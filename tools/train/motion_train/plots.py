"""The loss curves of a run, drawn from its log."""

import json
import sys


def draw_loss_log(log_path, out_png, keep, left, right, ylabel, title):
    """Draw a JSON-lines training log: `left` curves [(key, label, style)], or a function of the
    kept rows giving them, on a log axis and one `right` curve (key, label, axis label) or None
    on a linear one, over the rows `keep` accepts, the latest per step (a resumed run logs the
    steps after its last checkpoint again). Says so and draws nothing where matplotlib is
    missing."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print(f"note: matplotlib is not installed, so {out_png} is not drawn ({log_path} has the numbers)",
              file=sys.stderr, flush=True)
        return
    latest = {}
    for line in open(log_path):
        if line.strip():
            r = json.loads(line)
            if keep(r):
                latest[r["step"]] = r
    rows = [latest[k] for k in sorted(latest)]
    if not rows:
        return
    fig, ax = plt.subplots(figsize=(7, 4))
    for key, label, style in (left(rows) if callable(left) else left):
        sel = [r for r in rows if key in r]
        if sel:
            ax.plot([r["step"] for r in sel], [r[key] for r in sel], style, label=label)
    sr = [r for r in rows if right and right[0] in r]
    if sr:
        ax2 = ax.twinx()
        ax2.plot([r["step"] for r in sr], [r[right[0]] for r in sr], "m^--", label=right[1])
        ax2.set_ylabel(right[2])
        ax2.legend(fontsize=8, loc="upper right")
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper left" if sr else "best")
    fig.tight_layout()
    fig.savefig(out_png, dpi=100)
    plt.close(fig)


def plot_losses(log_path, out_png, stage):
    draw_loss_log(
        log_path, out_png, lambda r: r.get("stage") == stage,
        lambda rows: [(k, k, "-") for k in rows[-1] if k.startswith("loss")] + [("val", "val (pos L2)", "k.-")],
        ("val_sampled_mm", "val, whole sampler: mean joint error (mm, right axis)", "mm"),
        "loss (m²)" if stage == "ae" else "loss (latent / its variance; decoded terms in dm²)",
        f"HumanFlow training, stage {stage}")
