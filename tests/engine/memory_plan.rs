//! Memory planned by lifetime: a program's intermediates share buffers only where their
//! dispatch ranges do not overlap, the results are those of a buffer each, kept outputs stay
//! readable, and misuse is an error.

use crate::common;

use common::{check_values, gpu, rng, upload};
use humanflow::ops::elementwise::{record_add, record_scale};
use humanflow::{Program, Tensor};

#[test]
fn intermediates_share_buffers_and_give_the_same_results() {
    let g = gpu();
    let mut r = rng("memory plan");
    let n = 1037; // not a multiple of any workgroup
    let a_host = r.vec(n, -2.0, 2.0);
    let a = upload("a", &[n], &a_host);
    // a → s1 = 2a → s2 = s1 + a → s3 = 3·s2 → s4 = s3 + s1 → out = s4 + s2: s1 and s2 live long,
    // s3 dies at its last use, s4 can take a dead tenant's buffer.
    let s: Vec<Tensor> = (1..=4)
        .map(|i| Tensor::scratch(g, &format!("s{i}"), &[n]))
        .collect();
    let out = Tensor::zeros(g, "out", &[n]);
    let mut p = Program::new();
    record_scale(g, &mut p, "s1", &a, 2.0, &s[0]).unwrap();
    record_add(g, &mut p, "s2", &s[0], &a, &s[1]).unwrap();
    record_scale(g, &mut p, "s3", &s[1], 3.0, &s[2]).unwrap();
    record_add(g, &mut p, "s4", &s[2], &s[0], &s[3]).unwrap();
    // A longer chain after s4 so that dead buffers are reused: t_k = 0.5·t_{k−1}.
    let mut last = s[3].clone();
    for k in 0..6 {
        let t = Tensor::scratch(g, &format!("t{k}"), &[n]);
        record_scale(g, &mut p, "t", &last, 0.5, &t).unwrap();
        last = t;
    }
    record_add(g, &mut p, "out", &last, &s[1], &out).unwrap();
    p.keep(&s[1]);
    assert!(p.scratch().is_none(), "nothing placed before finish");
    p.finish(g).unwrap();
    let report = p.scratch().unwrap();
    assert_eq!(report.tensors, 10);
    assert!(
        report.buffers < report.tensors && report.bytes < report.unshared_bytes,
        "{report:?}"
    );
    out.poison(g);
    p.run(g).unwrap();
    let want: Vec<f64> = a_host
        .iter()
        .map(|&v| {
            let v = v as f64;
            let (s1, s2) = (2.0 * v, 3.0 * v);
            (3.0 * s2 + s1) / 64.0 + s2
        })
        .collect();
    check_values("planned chain", &out.read_f32(g).unwrap(), &want, 1e-6);
    // The kept intermediate is readable and right; an unkept one is an error, not stale data.
    let s2: Vec<f64> = a_host.iter().map(|&v| 3.0 * v as f64).collect();
    check_values("kept s2", &s[1].read_f32(g).unwrap(), &s2, 1e-6);
    let e = s[2].read_f32(g).unwrap_err();
    assert!(e.to_string().contains("keep"), "{e}");
    // Running again gives the same (intermediates are rewritten before they are read).
    p.run(g).unwrap();
    check_values("second run", &out.read_f32(g).unwrap(), &want, 1e-6);
}

#[test]
fn misuse_is_an_error() {
    let g = gpu();
    let n = 64;
    let a = upload("a", &[n], &vec![1.0; n]);
    let shared = Tensor::scratch(g, "shared", &[n]);
    let y1 = Tensor::zeros(g, "y1", &[n]);
    let mut p1 = Program::new();
    record_scale(g, &mut p1, "p1", &a, 2.0, &shared).unwrap();
    record_scale(g, &mut p1, "p1.out", &shared, 1.0, &y1).unwrap();
    p1.run(g).unwrap();
    // Unplaced scratch cannot be read or written.
    let fresh = Tensor::scratch(g, "fresh", &[n]);
    assert!(fresh.read_f32(g).is_err());
    assert!(fresh.write_f32(g, &vec![0.0; n]).is_err());
    // An intermediate belongs to one program.
    let y2 = Tensor::zeros(g, "y2", &[n]);
    let mut p2 = Program::new();
    record_scale(g, &mut p2, "p2", &shared, 2.0, &y2).unwrap();
    let e = p2.run(g).unwrap_err();
    assert!(e.to_string().contains("another program"), "{e}");
    // A finished program takes no more dispatches, and cannot be extended.
    let e = record_scale(g, &mut p1, "late", &a, 1.0, &y2).unwrap_err();
    assert!(e.to_string().contains("finished"), "{e}");
    assert!(Program::new().extend(p1).is_err());
}
