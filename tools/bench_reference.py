#!/usr/bin/env python3
"""Time the reference model on this machine, in PyTorch and in ONNX Runtime, for the same calls
as `cargo bench --bench end_to_end`: tracking + forecasting with 1 and 10 samples (E_B once,
E_S once, the DDPM loop, D) and the policy's act() (10 Euler steps), batch 1.

    python tools/bench_reference.py [WEIGHTS] [--threads N] [--runs N] [--engine]

With --engine it also runs `cargo bench --bench end_to_end` in the same run and prints the
engine's median beside the references, with the ratios.

WEIGHTS is an engine file (default: the paper-size fixture); its tensors load straight into the
reference modules. ONNX Runtime needs `pip install onnx onnxruntime`; without them its rows say so.
"""

import argparse
import json
import os
import statistics
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import torch  # noqa: E402
from torch import nn  # noqa: E402
from safetensors import safe_open  # noqa: E402

from humanflow_ref import HumanFlow, policy_act, sample_latent  # noqa: E402


def load(path):
    if path.endswith(".gz"):
        import gzip
        raw = os.path.join(tempfile.mkdtemp(), "model.safetensors")
        with gzip.open(path, "rb") as src, open(raw, "wb") as dst:
            dst.write(src.read())
        path = raw
    f = safe_open(path, "pt")
    cfg = json.loads(f.metadata()["config"])
    model = HumanFlow(cfg)
    model.load_state_dict({k: f.get_tensor(k) for k in f.keys()}, strict=True)
    return model.eval(), cfg


class TrackForecast(nn.Module):
    def __init__(self, model, samples):
        super().__init__()
        self.model, self.samples = model, samples

    def forward(self, observation, grid, noise):
        z = self.model.encode_noisy(observation).expand(self.samples, -1, -1)
        zs = self.model.scene_encoder(grid).expand(self.samples, -1)
        return self.model.decode(sample_latent(self.model, z, zs, noise))


class Act(nn.Module):
    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, z_noisy, z_scene, goal, velocity, pitch, roll, y0):
        return policy_act(self.model, z_noisy, z_scene, goal, velocity, pitch, roll, y0)


def timeit(fn, runs):
    fn()
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times), min(times)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("weights", nargs="?", default=os.path.join(HERE, "..", "tests", "fixtures", "paper", "model.safetensors.gz"))
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--engine", action="store_true", help="also run the engine's end-to-end bench")
    args = ap.parse_args()
    engine = {}
    if args.engine:
        import subprocess
        r = subprocess.run(["cargo", "bench", "--bench", "end_to_end", "--", "--runs", str(args.runs), args.weights],
                           cwd=os.path.join(HERE, ".."), capture_output=True, text=True)
        print(r.stdout)
        # Rows: name, dispatches, scratch MB, (share of the weights), median ms, p99 ms, min ms.
        # act() is compared on the engine's fused path (its default).
        rows = {"track+forecast, 1 sample(s)": "track+forecast, 1 sample(s)",
                "track+forecast, 10 sample(s)": "track+forecast, 10 sample(s)",
                "act() (10 Euler steps), batch 1, Fused": "act() (10 Euler steps), batch 1"}
        for line in r.stdout.splitlines():
            for row, key in rows.items():
                if line.startswith(row + " "):
                    engine[key] = float(line[len(row):].split()[3])
    torch.set_num_threads(args.threads)
    model, cfg = load(args.weights)
    m, p = cfg["motion"], cfg["policy"]
    g = torch.Generator().manual_seed(0)
    obs = torch.randn(1, m["window"], m["noisy_encoder"]["in_features"], generator=g)
    grid = torch.randint(-1, 2, (1, 1, *m["scene_encoder"]["grid"]), generator=g).float()
    steps = len(m["diffusion"]["inference_timesteps"])

    calls = []
    for s in (1, 10):
        noise = torch.randn(steps, s, m["latent_tokens"], m["latent_dim"], generator=g)
        calls.append((f"track+forecast, {s} sample(s)", TrackForecast(model, s).eval(), (obs, grid, noise)))
    b = 1
    act_in = (torch.randn(b, p["latent_tokens"], p["latent_dim"], generator=g), torch.randn(b, p["latent_dim"], generator=g),
              torch.randn(b, 3, generator=g), torch.randn(b, 3, generator=g), torch.zeros(b), torch.zeros(b),
              torch.randn(b, p["controls"] * p["horizon"], generator=g))
    calls.append(("act() (10 Euler steps), batch 1", Act(model).eval(), act_in))

    try:
        import onnxruntime as ort
    except ImportError:
        ort = None
    print(f"torch {torch.__version__}, {args.threads} threads; onnxruntime {ort.__version__ if ort else 'not installed'}")
    print(f"{'call':<34} {'torch ms':>10} {'ORT ms':>10}" + (f" {'engine ms':>10} {'eng/torch':>10} {'eng/ORT':>8}" if engine else ""))
    with tempfile.TemporaryDirectory() as tmp, torch.no_grad():
        for name, module, inputs in calls:
            t_med, _ = timeit(lambda: module(*inputs), args.runs if "track" in name else 50)
            o_med = float("nan")
            if ort is not None:
                path = os.path.join(tmp, "m.onnx")
                try:
                    # The fused fast path of nn.TransformerEncoderLayer has no ONNX export.
                    torch.backends.mha.set_fastpath_enabled(False)
                    torch.onnx.export(module, inputs, path, opset_version=17, dynamo=False)
                    torch.backends.mha.set_fastpath_enabled(True)
                    so = ort.SessionOptions()
                    so.intra_op_num_threads = args.threads
                    sess = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
                    feed = {i.name: x.numpy() for i, x in zip(sess.get_inputs(), inputs)}
                    o_med, _ = timeit(lambda: sess.run(None, feed), args.runs if "track" in name else 50)
                except Exception as e:  # noqa: BLE001 - report and go on
                    print(f"  (ORT failed: {type(e).__name__}: {str(e).splitlines()[0][:200]})")
            row = f"{name:<34} {t_med:>10.2f} {o_med:>10.2f}"
            if name in engine:
                e = engine[name]
                row += f" {e:>10.2f} {e / t_med:>9.1f}× {e / o_med:>7.1f}×"
            print(row)


if __name__ == "__main__":
    main()
