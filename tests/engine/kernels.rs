//! Every kernel against its plain-Rust f64 reference (`humanflow::reference`), on fresh random
//! data, at the models' shapes and at awkward ones (sizes not multiples of 4 or of the tile,
//! batch 1 and 10, sequences 12 and 13), with outputs poisoned with NaN before each run.
//!
//! Error measure: |got − ref| / (|ref| + rms(ref)), per element, maximum over the output.
//! Tolerances: 1e-5 for every f32 kernel whose reductions are a few thousand terms or less;
//! 5e-6 for the normal generator (its own log and turn polynomials, ~4e-7 measured); exact for
//! data movement.

use crate::common;

use common::{check, gpu, output, rng, upload};
use humanflow::ops::{
    attention, conv1d::Conv1d, conv3d::Conv3d, elementwise, embedding, film, layer_norm::LayerNorm,
    pool, random, sampler, upsample, Activation,
};
use humanflow::reference;
use humanflow::Program;

/// The f32 kernels' tolerance (see above).
pub(crate) const TOL: f64 = 1e-5;

fn layer_norm_case(rows: usize, d: usize, residual: bool) {
    let mut r = rng("layer_norm");
    let x = r.vec(rows * d, -3.0, 3.0);
    let res = r.vec(rows * d, -3.0, 3.0);
    let g = r.vec(d, 0.5, 1.5);
    let b = r.vec(d, -0.5, 0.5);
    let ln = LayerNorm::new(gpu(), "ln", &g, &b, d, 1e-5).unwrap();
    let xt = upload("x", &[rows, d], &x);
    let rt = upload("r", &[rows, d], &res);
    let yt = output("y", &[rows, d]);
    let mut p = Program::new();
    ln.record(gpu(), &mut p, &xt, residual.then_some(&rt), &yt, rows)
        .unwrap();
    let want = reference::layer_norm(&x, residual.then_some(&res), &g, &b, rows, d, 1e-5);
    check(
        &format!("layer norm {rows}×{d} residual {residual}"),
        &p,
        &yt,
        &want,
        TOL,
    );
}

#[test]
fn layer_norm_with_and_without_residual() {
    for (rows, d) in [(120, 256), (12, 128), (13, 250), (1, 7), (130, 66)] {
        layer_norm_case(rows, d, false);
        layer_norm_case(rows, d, true);
    }
}

fn attention_case(batch: usize, t: usize, h: usize, dh: usize) {
    let mut r = rng("attention");
    let qkv = r.vec(batch * t * 3 * h * dh, -1.5, 1.5);
    let qt = upload("qkv", &[batch * t, 3 * h * dh], &qkv);
    let ot = output("o", &[batch * t, h * dh]);
    let mut p = Program::new();
    attention::record(gpu(), &mut p, "attn", &qt, &ot, batch, t, h, dh).unwrap();
    let want = reference::attention(&qkv, batch, t, h, dh);
    check(
        &format!("attention {batch}×{h}×{t}×{dh}"),
        &p,
        &ot,
        &want,
        TOL,
    );
}

#[test]
fn attention_at_model_and_awkward_shapes() {
    attention_case(10, 12, 8, 32); // denoiser, 10 samples
    attention_case(1, 12, 8, 16); // motion encoder
    attention_case(1, 13, 8, 32);
    attention_case(3, 13, 3, 5);
    attention_case(2, 1, 2, 4); // one token: softmax of one score
    attention_case(1, 48, 1, 128);
}

#[test]
fn attention_rejects_head_dim_over_limit() {
    let t = upload("qkv", &[1, 3 * 129], &vec![0.0; 3 * 129]);
    let o = output("o", &[1, 129]);
    let e = attention::record(gpu(), &mut Program::new(), "attn", &t, &o, 1, 1, 1, 129)
        .err()
        .unwrap();
    assert!(e.to_string().contains("head dimension 129"), "{e}");
}

#[test]
fn film_broadcasts_per_sample() {
    for (b, t, d) in [(10, 12, 256), (1, 13, 130), (3, 5, 7)] {
        let mut r = rng("film");
        let h = r.vec(b * t * d, -2.0, 2.0);
        let gb = r.vec(b * 2 * d, -1.0, 1.0);
        let ht = upload("h", &[b, t, d], &h);
        let gt = upload("gb", &[b, 2 * d], &gb);
        let yt = output("y", &[b, t, d]);
        let mut p = Program::new();
        film::record(gpu(), &mut p, "film", &ht, &gt, &yt, b, t, d).unwrap();
        check(
            &format!("film {b}×{t}×{d}"),
            &p,
            &yt,
            &reference::film(&h, &gb, b, t, d),
            TOL,
        );
    }
}

#[allow(clippy::too_many_arguments)]
fn conv1d_case(
    b: usize,
    l: usize,
    cin: usize,
    cout: usize,
    k: usize,
    s: usize,
    pad: usize,
    act: Activation,
) {
    let mut r = rng("conv1d");
    let sc = 1.0 / ((cin * k) as f32).sqrt();
    let x = r.vec(b * l * cin, -1.0, 1.0);
    let w = r.vec(cout * cin * k, -sc, sc);
    let bias = r.vec(cout, -0.3, 0.3);
    let conv = Conv1d::new(gpu(), "conv", &w, Some(&bias), cin, cout, k, s, pad, act).unwrap();
    let lo = conv.out_length(l).unwrap();
    let xt = upload("x", &[b, l, cin], &x);
    let yt = output("y", &[b, lo, cout]);
    let mut p = Program::new();
    conv.record(gpu(), &mut p, &xt, &yt, b, l).unwrap();
    let want = reference::conv1d(&x, &w, Some(&bias), b, l, cin, cout, k, s, pad, act);
    check(
        &format!("conv1d {b}×{l}×{cin}→{cout} k{k} s{s} p{pad}"),
        &p,
        &yt,
        &want,
        TOL,
    );
}

#[test]
fn conv1d_at_model_and_awkward_shapes() {
    conv1d_case(10, 48, 66, 128, 3, 2, 1, Activation::Relu); // E: first down block
    conv1d_case(10, 48, 88, 128, 3, 2, 1, Activation::Relu); // E_B: joints + mask
    conv1d_case(1, 24, 128, 128, 1, 1, 0, Activation::Relu);
    conv1d_case(10, 24, 128, 128, 3, 1, 1, Activation::Relu); // D: up block
    conv1d_case(1, 48, 128, 66, 1, 1, 0, Activation::None); // D: projection
    conv1d_case(1, 13, 5, 7, 3, 2, 1, Activation::Relu);
    conv1d_case(3, 12, 9, 6, 3, 1, 1, Activation::None);
    conv1d_case(2, 7, 3, 10, 5, 3, 2, Activation::Relu);
}

#[test]
fn conv1d_rejects_input_shorter_than_kernel() {
    let conv = Conv1d::new(
        gpu(),
        "down.0.c1",
        &[0.0; 2 * 3 * 5],
        None,
        3,
        2,
        5,
        1,
        0,
        Activation::None,
    )
    .unwrap();
    let x = upload("x", &[1, 3, 3], &[0.0; 9]);
    let y = output("y", &[1, 1, 2]);
    let e = conv
        .record(gpu(), &mut Program::new(), &x, &y, 1, 3)
        .err()
        .unwrap();
    assert!(
        e.to_string().contains("down.0.c1") && e.to_string().contains("shorter than the kernel"),
        "{e}"
    );
}

#[test]
fn upsample_nearest() {
    for (b, l, c, f) in [(10, 12, 128, 2), (1, 13, 7, 2), (2, 5, 3, 3)] {
        let mut r = rng("upsample");
        let x = r.vec(b * l * c, -1.0, 1.0);
        let xt = upload("x", &[b, l, c], &x);
        let yt = output("y", &[b, l * f, c]);
        let mut p = Program::new();
        upsample::record(gpu(), &mut p, "up", &xt, &yt, b, l, c, f).unwrap();
        check(
            &format!("upsample {b}×{l}×{c} ×{f}"),
            &p,
            &yt,
            &reference::upsample(&x, b, l, c, f),
            0.0,
        );
    }
}

fn conv3d_case(b: usize, grid: [usize; 3], cin: usize, cout: usize, act: Activation) {
    let mut r = rng("conv3d");
    let vox: usize = grid.iter().product();
    let sc = 1.0 / ((cin * 27) as f32).sqrt();
    // Occupancy-like input for one channel (−1 free, 0 unknown, +1 occupied), dense otherwise.
    let x: Vec<f32> = if cin == 1 {
        (0..b * vox)
            .map(|_| r.uniform(0.0, 3.0).floor() - 1.0)
            .collect()
    } else {
        r.vec(b * vox * cin, 0.0, 1.0)
    };
    let w = r.vec(cout * cin * 27, -sc, sc);
    let bias = r.vec(cout, -0.1, 0.1);
    let conv = Conv3d::new(gpu(), "conv3d", &w, Some(&bias), cin, cout, act).unwrap();
    let xt = upload("x", &[b, vox, cin], &x);
    let yt = output("y", &[b, vox, cout]);
    let mut p = Program::new();
    conv.record(gpu(), &mut p, &xt, &yt, b, grid).unwrap();
    let want = reference::conv3d(&x, &w, Some(&bias), b, grid, cin, cout, act);
    check(
        &format!("conv3d {b}×{grid:?} {cin}→{cout}"),
        &p,
        &yt,
        &want,
        TOL,
    );
}

#[test]
fn conv3d_at_scene_encoder_shapes() {
    conv3d_case(1, [32, 32, 16], 1, 8, Activation::Relu);
    conv3d_case(1, [32, 32, 16], 8, 16, Activation::Relu);
    conv3d_case(1, [32, 32, 16], 16, 32, Activation::Relu);
}

#[test]
fn conv3d_at_awkward_shapes() {
    conv3d_case(2, [5, 6, 7], 3, 10, Activation::Relu); // partial vec4 tile
    conv3d_case(1, [3, 1, 4], 2, 40, Activation::None); // two channel tiles
    conv3d_case(10, [4, 4, 2], 1, 8, Activation::Relu); // batch 10
    conv3d_case(2, [3, 4, 13], 2, 5, Activation::Relu); // z blocks of 8: one full, one partial
}

#[test]
fn global_average_pool() {
    for (b, v, c) in [(1, 32 * 32 * 16, 32), (2, 1000, 7), (10, 255, 3), (1, 1, 5)] {
        let mut r = rng("pool");
        let x = r.vec(b * v * c, 0.0, 2.0);
        let xt = upload("x", &[b, v, c], &x);
        let st = output("scratch", &[pool::scratch_len(b, v, c)]);
        let yt = output("y", &[b, c]);
        let mut p = Program::new();
        pool::record_global_average(gpu(), &mut p, "pool", &xt, &st, &yt, b, v, c).unwrap();
        check(
            &format!("pool {b}×{v}×{c}"),
            &p,
            &yt,
            &reference::global_average(&x, b, v, c),
            TOL,
        );
    }
}

#[test]
fn elementwise_add_scale_broadcast() {
    let mut r = rng("elementwise");
    for n in [1, 1001, 120 * 256] {
        let a = r.vec(n, -1.0, 1.0);
        let b = r.vec(n, -1.0, 1.0);
        let (at, bt, yt, st) = (
            upload("a", &[n], &a),
            upload("b", &[n], &b),
            output("y", &[n]),
            output("s", &[n]),
        );
        let mut p = Program::new();
        elementwise::record_add(gpu(), &mut p, "add", &at, &bt, &yt).unwrap();
        let want: Vec<f64> = a.iter().zip(&b).map(|(x, y)| (*x + *y) as f64).collect();
        check(&format!("add {n}"), &p, &yt, &want, 0.0);
        let mut p = Program::new();
        elementwise::record_scale(gpu(), &mut p, "scale", &at, -0.37, &st).unwrap();
        let want: Vec<f64> = a.iter().map(|x| (*x * -0.37f32) as f64).collect();
        check(&format!("scale {n}"), &p, &st, &want, 0.0);
    }
    for (rows, cols, group) in [(120, 256, 12), (13, 7, 13), (6, 5, 1)] {
        let a = r.vec(rows * cols, -1.0, 1.0);
        let b = r.vec(rows / group * cols, -1.0, 1.0);
        let (at, bt, yt) = (
            upload("a", &[rows, cols], &a),
            upload("b", &[rows / group, cols], &b),
            output("y", &[rows, cols]),
        );
        let mut p = Program::new();
        elementwise::record_add_broadcast(gpu(), &mut p, "bcast", &at, &bt, &yt, rows, cols, group)
            .unwrap();
        let want: Vec<f64> = (0..rows * cols)
            .map(|i| (a[i] + b[(i / cols / group) * cols + i % cols]) as f64)
            .collect();
        check(
            &format!("add_broadcast {rows}×{cols}/{group}"),
            &p,
            &yt,
            &want,
            0.0,
        );
    }
}

#[test]
fn elementwise_concat_and_slice_columns() {
    // Copies: exact (tolerance 0). Widths that are not multiples of 4 or 64.
    let mut r = rng("concat slice");
    for (rows, ca, cb) in [(12, 128, 128), (7, 5, 3), (37, 1, 66)] {
        let a = r.vec(rows * ca, -1.0, 1.0);
        let b = r.vec(rows * cb, -1.0, 1.0);
        let w = ca + cb;
        let (at, bt, yt) = (
            upload("a", &[rows, ca], &a),
            upload("b", &[rows, cb], &b),
            output("y", &[rows, w]),
        );
        let mut p = Program::new();
        elementwise::record_concat(gpu(), &mut p, "concat", &at, &bt, &yt, rows, ca, cb).unwrap();
        let want: Vec<f64> = (0..rows * w)
            .map(|i| {
                let (row, c) = (i / w, i % w);
                if c < ca {
                    a[row * ca + c] as f64
                } else {
                    b[row * cb + c - ca] as f64
                }
            })
            .collect();
        check(&format!("concat {rows}×({ca}+{cb})"), &p, &yt, &want, 0.0);
        // Both halves back out of the concatenation, and a block in the middle.
        let y = yt.read_f32(gpu()).unwrap();
        let yc = upload("yc", &[rows, w], &y);
        for (offset, width) in [(0, ca), (ca, cb), (w / 3, w - w / 3 - 1)] {
            if width == 0 {
                continue;
            }
            let st = output("s", &[rows, width]);
            let mut p = Program::new();
            elementwise::record_slice(gpu(), &mut p, "slice", &yc, &st, rows, w, offset, width)
                .unwrap();
            let want: Vec<f64> = (0..rows * width)
                .map(|i| y[(i / width) * w + offset + i % width] as f64)
                .collect();
            check(
                &format!("slice {rows}×{w} [{offset}..{}]", offset + width),
                &p,
                &st,
                &want,
                0.0,
            );
        }
    }
    // A slice past the last column, or of nothing, is a typed error naming the columns.
    let a = upload("a", &[2, 4], &[0.0; 8]);
    let y = output("y", &[2, 3]);
    let e =
        elementwise::record_slice(gpu(), &mut Program::new(), "s", &a, &y, 2, 4, 2, 3).unwrap_err();
    assert!(e.to_string().contains("columns 2..5 of 4"), "{e}");
    let e = elementwise::record_concat(gpu(), &mut Program::new(), "c", &a, &a, &y, 2, 4, 0)
        .unwrap_err();
    assert!(e.to_string().contains("4 and 0 columns"), "{e}");
}

#[test]
fn positional_encoding() {
    // Values are in [−1, 1]; the f32 angle of position ≤ 48 costs a few 1e-6 absolute.
    for (b, t, d) in [(10, 12, 128), (1, 13, 250), (2, 48, 256), (1, 3, 7)] {
        let mut r = rng("positional");
        let x = r.vec(b * t * d, -1.0, 1.0);
        let xt = upload("x", &[b, t, d], &x);
        let yt = output("y", &[b, t, d]);
        let mut p = Program::new();
        embedding::record_add_positional(gpu(), &mut p, "pe", &xt, &yt, b, t, d).unwrap();
        check(
            &format!("positional {b}×{t}×{d}"),
            &p,
            &yt,
            &reference::add_positional(&x, b, t, d),
            TOL,
        );
    }
}

#[test]
fn timestep_embedding_lookup() {
    let mut r = rng("gather");
    let (rows, d) = (100, 256);
    let table = r.vec(rows * d, -1.0, 1.0);
    let idx: Vec<u32> = vec![90, 80, 0, 99, 10, 10, 45, 1, 2, 3];
    let tt = upload("t_emb", &[rows, d], &table);
    let it = humanflow::Tensor::from_u32(gpu(), "t", &[idx.len()], &idx).unwrap();
    let yt = output("y", &[idx.len(), d]);
    let mut p = Program::new();
    embedding::record_gather_rows(gpu(), &mut p, "t_emb", &tt, &it, &yt, rows, d).unwrap();
    let want: Vec<f64> = idx
        .iter()
        .flat_map(|&i| {
            table[i as usize * d..(i as usize + 1) * d]
                .iter()
                .map(|&v| v as f64)
        })
        .collect();
    check("gather rows", &p, &yt, &want, 0.0);
    // An index past the table is loud (NaN), never clamped to the last row.
    it.write_u32(gpu(), &[100, 0, 0, 0, 0, 0, 0, 0, 0, 0])
        .unwrap();
    p.run(gpu()).unwrap();
    let got = yt.read_f32(gpu()).unwrap();
    assert!(got[..d].iter().all(|v| v.is_nan()));
    assert!(got[d..].iter().all(|v| v.is_finite()));
}

#[test]
fn ddpm_and_euler_updates() {
    let mut r = rng("sampler");
    let n = 10 * 12 * 128 + 3;
    let x0 = r.vec(n, -2.0, 2.0);
    let xt = r.vec(n, -2.0, 2.0);
    let eps = r.vec(n, -3.0, 3.0);
    let (x0t, xtt, et, out) = (
        upload("x0", &[n], &x0),
        upload("xt", &[n], &xt),
        upload("eps", &[n], &eps),
        output("out", &[n]),
    );
    // ᾱ of the paper's schedule at t = 50 and s = 40.
    let abar = |t: usize| {
        (0..=t)
            .map(|i| 1.0 - (1e-4 + (2e-2 - 1e-4) * i as f64 / 99.0))
            .product::<f64>()
    };
    for (t, s, noise) in [(50usize, 40isize, true), (0, -1, false)] {
        let (at, as_) = (abar(t), if s < 0 { 1.0 } else { abar(s as usize) });
        let step = sampler::DdpmStep::new(at, as_, noise);
        let mut p = Program::new();
        sampler::record_ddpm_posterior(gpu(), &mut p, "ddpm", step, &x0t, &xtt, &et, &out).unwrap();
        let alpha = at / as_;
        let beta = 1.0 - alpha;
        let sigma = if noise {
            ((1.0 - as_) / (1.0 - at) * beta).sqrt()
        } else {
            0.0
        };
        let want: Vec<f64> = (0..n)
            .map(|i| {
                as_.sqrt() * beta / (1.0 - at) * x0[i] as f64
                    + alpha.sqrt() * (1.0 - as_) / (1.0 - at) * xt[i] as f64
                    + sigma * eps[i] as f64
            })
            .collect();
        check(&format!("ddpm {t}→{s}"), &p, &out, &want, TOL);
    }
    let a90 = abar(90);
    let mut p = Program::new();
    sampler::record_ddpm_start(gpu(), &mut p, "start", a90, &x0t, &et, &out).unwrap();
    let want: Vec<f64> = (0..n)
        .map(|i| a90.sqrt() * x0[i] as f64 + (1.0 - a90).sqrt() * eps[i] as f64)
        .collect();
    check("ddpm start", &p, &out, &want, TOL);
    let mut p = Program::new();
    sampler::record_euler_step(gpu(), &mut p, "euler", 0.1, &x0t, &xtt, &out).unwrap();
    let want: Vec<f64> = (0..n).map(|i| xt[i] as f64 + 0.1 * x0[i] as f64).collect();
    check("euler", &p, &out, &want, TOL);
}

#[test]
fn philox_known_answers() {
    // Random123's published test vectors for philox4x32-10.
    assert_eq!(
        reference::philox4x32_10([0; 4], [0; 2]),
        [0x6627e8d5, 0xe169c58d, 0xbc57ac4c, 0x9b00dbd8]
    );
    assert_eq!(
        reference::philox4x32_10([0xffffffff; 4], [0xffffffff; 2]),
        [0x408f276d, 0x41c83b0e, 0xa20bc7c6, 0x6d5451fd]
    );
    assert_eq!(
        reference::philox4x32_10(
            [0x243f6a88, 0x85a308d3, 0x13198a2e, 0x03707344],
            [0xa4093822, 0x299f31d0]
        ),
        [0xd16cfe09, 0x94fdcceb, 0x5001e420, 0x24126ea1]
    );
}

#[test]
fn normal_generator_matches_reference_and_statistics() {
    let n = 10 * 12 * 128 * 10 + 3;
    let seed = 0x1234_5678_9abc_def0u64 ^ rng("normals").next_u64();
    let yt = output("noise", &[n]);
    let mut p = Program::new();
    let st = random::seed_tensor(gpu(), seed);
    random::record_fill_normal(gpu(), &mut p, "normal", &yt, &st, 3).unwrap();
    let want = reference::normals(seed, 3, n);
    check("philox normals", &p, &yt, &want, 5e-6);
    let got = yt.read_f32(gpu()).unwrap();
    let mean = got.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
    let var = got.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n as f64;
    // 153 603 draws: the standard error of the mean is 0.0026, of the variance 0.0036.
    assert!(mean.abs() < 0.013, "mean {mean}");
    assert!((var - 1.0).abs() < 0.018, "variance {var}");
    let tail = got.iter().filter(|v| v.abs() > 1.959_964).count() as f64 / n as f64;
    assert!(
        (tail - 0.05).abs() < 0.003,
        "two-sided 5% tail holds {tail}"
    );
    // Another stream gives other numbers; the same (seed, stream) gives the same ones.
    let other = output("noise2", &[n]);
    let mut p2 = Program::new();
    random::record_fill_normal(gpu(), &mut p2, "normal", &other, &st, 4).unwrap();
    p2.run(gpu()).unwrap();
    let o = other.read_f32(gpu()).unwrap();
    let same = got.iter().zip(&o).filter(|(a, b)| a == b).count();
    assert!(same < 5, "streams 3 and 4 share {same} values");
    p.run(gpu()).unwrap();
    assert_eq!(yt.read_f32(gpu()).unwrap(), got);
    // A new seed written into the planned program's seed buffer gives the reference's numbers
    // for that seed.
    random::set_seed(gpu(), &st, seed ^ 0xdead_beef).unwrap();
    check(
        "philox normals, reseeded",
        &p,
        &yt,
        &reference::normals(seed ^ 0xdead_beef, 3, n),
        5e-6,
    );
}
