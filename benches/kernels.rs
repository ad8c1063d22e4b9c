//! Kernel microbenchmarks at the models' shapes.
//!
//! `cargo bench --bench kernels [-- --reps N] [-- --filter NAME]`
//!
//! Each kernel is recorded REPS times into one program (one compute pass). Per-dispatch times
//! come from timestamp queries where the adapter has them (the median over the reps), else from
//! the host clock around the whole pass divided by REPS. In the same run, a pure-FMA probe and a
//! vec4 copy give the adapter's practical peak compute and bandwidth, and every kernel is shown
//! as a fraction of them, so figures from noisy shared machines can be compared by ratio.

use std::time::Instant;

use humanflow::ops::{
    attention,
    conv1d::Conv1d,
    conv3d::Conv3d,
    elementwise, embedding, film,
    layer_norm::LayerNorm,
    linear::{Linear, Tiling},
    pool, probe, random, sampler, upsample, Activation,
};
use humanflow::rng::Rng;
use humanflow::{Gpu, Program, Tensor};

struct Case {
    name: String,
    shape: String,
    flops: f64,
    bytes: f64,
    program: Program,
}

/// Builds one benchmark case with fresh data.
type MakeCase<'a> = Box<dyn Fn(&mut Rng) -> Case + 'a>;

struct Row {
    name: String,
    shape: String,
    micros: f64,
    gflops: f64,
    gbs: f64,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

fn measure(gpu: &Gpu, case: &Case, reps: usize) -> Row {
    // Warm-up: pays the pipeline's first-dispatch compile.
    case.program.run(gpu).unwrap();
    let micros = if gpu.report().timestamps {
        let mut all = Vec::new();
        for _ in 0..3 {
            let t = case.program.run_timed(gpu).unwrap();
            all.extend(t.dispatches.iter().map(|d| d.micros));
        }
        median(all)
    } else {
        let t0 = Instant::now();
        case.program.run(gpu).unwrap();
        t0.elapsed().as_secs_f64() * 1e6 / reps as f64
    };
    Row {
        name: case.name.clone(),
        shape: case.shape.clone(),
        micros,
        gflops: case.flops / micros / 1e3,
        gbs: case.bytes / micros / 1e3,
    }
}

fn t(gpu: &Gpu, rng: &mut Rng, name: &str, shape: &[usize]) -> Tensor {
    let n: usize = shape.iter().product();
    Tensor::from_f32(gpu, name, shape, &rng.vec(n, -1.0, 1.0)).unwrap()
}

fn repeat(reps: usize, mut f: impl FnMut(&mut Program)) -> Program {
    let mut p = Program::new();
    for _ in 0..reps {
        f(&mut p);
    }
    p
}

#[allow(clippy::too_many_arguments)]
fn linear_case(
    gpu: &Gpu,
    rng: &mut Rng,
    reps: usize,
    m: usize,
    k: usize,
    n: usize,
    act: Activation,
    tiling: Option<Tiling>,
    subgroups: Option<bool>,
) -> Case {
    let w = rng.vec(n * k, -0.05, 0.05);
    let b = rng.vec(n, -0.1, 0.1);
    let mut lin = Linear::new(gpu, "linear", &w, Some(&b), k, n, act).unwrap();
    if let Some(t) = tiling {
        lin = lin.with_tiling(t).unwrap();
    }
    if let Some(on) = subgroups {
        lin = lin.with_subgroups(gpu, on).unwrap();
    }
    let tag = format!(
        "{}×{}{}{}",
        lin.tiling().rows,
        4 * lin.tiling().cols4,
        if lin.uses_subgroups() { " sg" } else { "" },
        if tiling.is_none() { " (default)" } else { "" }
    );
    let x = t(gpu, rng, "x", &[m, k]);
    let y = Tensor::zeros(gpu, "y", &[m, n]);
    Case {
        name: format!("linear {act:?} {tag}").replace("None", "plain"),
        shape: format!("[{m}×{k}]·[{k}×{n}]"),
        flops: 2.0 * (m * n * k) as f64,
        bytes: 4.0 * (m * k + n * k + m * n + n) as f64,
        program: repeat(reps, |p| lin.record(gpu, p, &x, &y, m).unwrap()),
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let arg = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let reps: usize = arg("--reps").and_then(|s| s.parse().ok()).unwrap_or(20);
    let filter = arg("--filter");
    let gpu = Gpu::new().expect("no adapter");
    let r = gpu.report();
    println!(
        "adapter: {} ({:?}, {} {})",
        r.info.name, r.info.backend, r.info.driver, r.info.driver_info
    );
    println!(
        "timing: {} ({} dispatches per kernel in one pass)\n",
        if r.timestamps {
            "timestamp queries, median per dispatch"
        } else {
            "host clock / reps"
        },
        reps
    );
    let mut rng = Rng::new(7);

    // Probes.
    let sink = Tensor::zeros(&gpu, "sink", &[4 * 1024]);
    let invocations = if gpu.is_software() {
        64 * 64
    } else {
        64 * 4096
    };
    let iters = if gpu.is_software() { 2048 } else { 8192 };
    // The probe's best over chain counts is the adapter's practical FMA peak.
    let mut fma_row: Option<Row> = None;
    for chains in [1u32, 2, 3, 4, 6, 8] {
        let mut fl = 0.0;
        let fma = repeat(reps.min(5), |p| {
            fl = probe::record_fma(&gpu, p, &sink, invocations, iters, chains).unwrap()
        });
        let row = measure(
            &gpu,
            &Case {
                name: format!("fma probe ({chains} chains)"),
                shape: format!("{invocations} inv × {iters} it"),
                flops: fl,
                bytes: 0.0,
                program: fma,
            },
            reps,
        );
        eprintln!("  {}: {:.2} GFLOP/s", row.name, row.gflops);
        if fma_row.as_ref().is_none_or(|b| row.gflops > b.gflops) {
            fma_row = Some(row);
        }
    }
    let fma_row = fma_row.unwrap();
    let n_copy = 4 << 20;
    let (cx, cy) = (
        Tensor::zeros(&gpu, "cx", &[n_copy]),
        Tensor::zeros(&gpu, "cy", &[n_copy]),
    );
    let mut cb = 0.0;
    let copy = repeat(reps, |p| {
        cb = probe::record_copy(&gpu, p, &cx, &cy).unwrap()
    });
    let copy_row = measure(
        &gpu,
        &Case {
            name: "copy probe".into(),
            shape: format!("{} MiB", (n_copy * 4) >> 20),
            flops: 0.0,
            bytes: cb,
            program: copy,
        },
        reps,
    );
    let peak_flops = fma_row.gflops;
    let peak_bw = copy_row.gbs;

    let mut cases: Vec<MakeCase> = Vec::new();
    let g = &gpu;
    // Denoiser linears: 10 samples × 12 tokens.
    // (tile, subgroup variant): the default, then each variant forced, interleaved.
    let variants = [
        (None, None),
        (Some(Tiling { rows: 8, cols4: 1 }), Some(false)),
        (Some(Tiling { rows: 8, cols4: 1 }), Some(true)),
        (Some(Tiling { rows: 4, cols4: 1 }), Some(false)),
        (Some(Tiling { rows: 4, cols4: 1 }), Some(true)),
        (Some(Tiling { rows: 6, cols4: 2 }), Some(false)),
    ];
    for (tiling, sg) in variants {
        if sg == Some(true) && !gpu.report().subgroups {
            continue;
        }
        cases.push(Box::new(move |r| {
            linear_case(g, r, reps, 120, 256, 1024, Activation::Gelu, tiling, sg)
        }));
        cases.push(Box::new(move |r| {
            linear_case(g, r, reps, 120, 1024, 256, Activation::None, tiling, sg)
        }));
    }
    cases.push(Box::new(move |r| {
        linear_case(g, r, reps, 120, 256, 768, Activation::None, None, None)
    }));
    cases.push(Box::new(move |r| {
        linear_case(g, r, reps, 12, 256, 1024, Activation::Gelu, None, None)
    }));
    cases.push(Box::new(move |r| {
        linear_case(g, r, reps, 12, 128, 512, Activation::Relu, None, None)
    }));
    cases.push(Box::new(move |r| {
        let (b, tk, h, dh) = (10, 12, 8, 32);
        let qkv = t(g, r, "qkv", &[b * tk, 3 * h * dh]);
        let o = Tensor::zeros(g, "o", &[b * tk, h * dh]);
        Case {
            name: "attention".into(),
            shape: format!("{b}×{h} heads×{tk}×{dh}"),
            flops: 4.0 * (b * h * tk * tk * dh) as f64,
            bytes: 4.0 * (qkv.numel() + o.numel()) as f64,
            program: repeat(reps, |p| {
                attention::record(g, p, "attn", &qkv, &o, b, tk, h, dh).unwrap()
            }),
        }
    }));
    cases.push(Box::new(move |r| {
        let (rows, d) = (120, 256);
        let ln =
            LayerNorm::new(g, "ln", &r.vec(d, 0.5, 1.5), &r.vec(d, -0.1, 0.1), d, 1e-5).unwrap();
        let x = t(g, r, "x", &[rows, d]);
        let res = t(g, r, "r", &[rows, d]);
        let y = Tensor::zeros(g, "y", &[rows, d]);
        Case {
            name: "add + layer norm".into(),
            shape: format!("[{rows}×{d}]"),
            flops: 10.0 * (rows * d) as f64,
            bytes: 4.0 * (3 * rows * d + 2 * d) as f64,
            program: repeat(reps, |p| ln.record(g, p, &x, Some(&res), &y, rows).unwrap()),
        }
    }));
    cases.push(Box::new(move |r| {
        let (b, tk, d) = (10, 12, 256);
        let h = t(g, r, "h", &[b, tk, d]);
        let gb = t(g, r, "gb", &[b, 2 * d]);
        let y = Tensor::zeros(g, "y", &[b, tk, d]);
        Case {
            name: "film".into(),
            shape: format!("[{b}×{tk}×{d}]"),
            flops: 2.0 * (b * tk * d) as f64,
            bytes: 4.0 * (2 * b * tk * d + 2 * b * d) as f64,
            program: repeat(reps, |p| {
                film::record(g, p, "film", &h, &gb, &y, b, tk, d).unwrap()
            }),
        }
    }));
    for (cin, l, k, s, pad) in [
        (88usize, 48usize, 3usize, 2usize, 1usize),
        (128, 24, 3, 1, 1),
    ] {
        cases.push(Box::new(move |r| {
            let (b, cout) = (10, 128);
            let conv = Conv1d::new(
                g,
                "conv1d",
                &r.vec(cout * cin * k, -0.05, 0.05),
                Some(&r.vec(cout, -0.1, 0.1)),
                cin,
                cout,
                k,
                s,
                pad,
                Activation::Relu,
            )
            .unwrap();
            let lo = conv.out_length(l).unwrap();
            let x = t(g, r, "x", &[b, l, cin]);
            let y = Tensor::zeros(g, "y", &[b, lo, cout]);
            Case {
                name: format!("conv1d k{k} s{s}"),
                shape: format!("{b}×{l}×{cin}→{lo}×{cout}"),
                flops: 2.0 * (b * lo * cout * cin * k) as f64,
                bytes: 4.0 * (x.numel() + y.numel() + cout * cin * k) as f64,
                program: repeat(reps, |p| conv.record(g, p, &x, &y, b, l).unwrap()),
            }
        }));
    }
    cases.push(Box::new(move |r| {
        let (b, l, c) = (10, 12, 128);
        let x = t(g, r, "x", &[b, l, c]);
        let y = Tensor::zeros(g, "y", &[b, 2 * l, c]);
        Case {
            name: "upsample ×2".into(),
            shape: format!("{b}×{l}×{c}"),
            flops: 0.0,
            bytes: 4.0 * (x.numel() + y.numel()) as f64,
            program: repeat(reps, |p| {
                upsample::record(g, p, "up", &x, &y, b, l, c, 2).unwrap()
            }),
        }
    }));
    for (cin, cout) in [(1usize, 8usize), (8, 16), (16, 32)] {
        cases.push(Box::new(move |r| {
            let grid = [32, 32, 16];
            let v = 32 * 32 * 16;
            let conv = Conv3d::new(
                g,
                "conv3d",
                &r.vec(cout * cin * 27, -0.05, 0.05),
                Some(&r.vec(cout, -0.1, 0.1)),
                cin,
                cout,
                Activation::Relu,
            )
            .unwrap();
            let x = t(g, r, "x", &[1, v, cin]);
            let y = Tensor::zeros(g, "y", &[1, v, cout]);
            let reps3 = reps.min(5);
            Case {
                name: "conv3d".into(),
                shape: format!("32×32×16 {cin}→{cout}"),
                flops: 2.0 * (v * cout * cin * 27) as f64,
                bytes: 4.0 * (x.numel() + y.numel() + cout * cin * 27) as f64,
                program: repeat(reps3, |p| conv.record(g, p, &x, &y, 1, grid).unwrap()),
            }
        }));
    }
    cases.push(Box::new(move |r| {
        let (b, v, c) = (1, 32 * 32 * 16, 32);
        let x = t(g, r, "x", &[b, v, c]);
        let s = Tensor::zeros(g, "s", &[pool::scratch_len(b, v, c)]);
        let y = Tensor::zeros(g, "y", &[b, c]);
        Case {
            name: "global avg pool (2 stages)".into(),
            shape: format!("{v}×{c}"),
            flops: (b * v * c) as f64,
            bytes: 4.0 * (x.numel() + y.numel()) as f64,
            program: repeat(reps, |p| {
                pool::record_global_average(g, p, "pool", &x, &s, &y, b, v, c).unwrap()
            }),
        }
    }));
    cases.push(Box::new(move |r| {
        let n = 10 * 12 * 256;
        let (a, b2, y) = (
            t(g, r, "a", &[n]),
            t(g, r, "b", &[n]),
            Tensor::zeros(g, "y", &[n]),
        );
        Case {
            name: "add".into(),
            shape: format!("{n}"),
            flops: n as f64,
            bytes: 12.0 * n as f64,
            program: repeat(reps, |p| {
                elementwise::record_add(g, p, "add", &a, &b2, &y).unwrap()
            }),
        }
    }));
    cases.push(Box::new(move |r| {
        let (b, tk, d) = (10, 12, 256);
        let x = t(g, r, "x", &[b, tk, d]);
        let y = Tensor::zeros(g, "y", &[b, tk, d]);
        Case {
            name: "positional encoding".into(),
            shape: format!("{b}×{tk}×{d}"),
            flops: 0.0,
            bytes: 8.0 * (b * tk * d) as f64,
            program: repeat(reps, |p| {
                embedding::record_add_positional(g, p, "pe", &x, &y, b, tk, d).unwrap()
            }),
        }
    }));
    cases.push(Box::new(move |r| {
        let n = 10 * 12 * 128;
        let y = Tensor::zeros(g, "noise", &[n]);
        let seed = random::seed_tensor(g, r.next_u64());
        Case {
            name: "philox normals".into(),
            shape: format!("{n}"),
            flops: 0.0,
            bytes: 4.0 * n as f64,
            program: repeat(reps, |p| {
                random::record_fill_normal(g, p, "rng", &y, &seed, 0).unwrap()
            }),
        }
    }));
    cases.push(Box::new(move |r| {
        let n = 10 * 12 * 128;
        let (x0, xt, e, o) = (
            t(g, r, "x0", &[n]),
            t(g, r, "xt", &[n]),
            t(g, r, "e", &[n]),
            Tensor::zeros(g, "o", &[n]),
        );
        let step = sampler::DdpmStep::new(0.5, 0.6, true);
        Case {
            name: "ddpm posterior".into(),
            shape: format!("{n}"),
            flops: 5.0 * n as f64,
            bytes: 16.0 * n as f64,
            program: repeat(reps, |p| {
                sampler::record_ddpm_posterior(g, p, "ddpm", step, &x0, &xt, &e, &o).unwrap()
            }),
        }
    }));

    let mut rows = vec![];
    for make in &cases {
        let case = make(&mut rng);
        if filter
            .as_ref()
            .is_some_and(|f| !case.name.contains(f.as_str()))
        {
            continue;
        }
        rows.push(measure(&gpu, &case, reps));
    }

    println!(
        "{:<28} {:<26} {:>10} {:>9} {:>8} {:>8} {:>8}",
        "kernel", "shape", "µs", "GFLOP/s", "GB/s", "%FMA", "%copy"
    );
    for row in [&fma_row, &copy_row].into_iter().chain(rows.iter()) {
        println!(
            "{:<28} {:<26} {:>10.1} {:>9.2} {:>8.2} {:>7.1}% {:>7.1}%",
            row.name,
            row.shape,
            row.micros,
            row.gflops,
            row.gbs,
            100.0 * row.gflops / peak_flops,
            100.0 * row.gbs / peak_bw
        );
    }
}
