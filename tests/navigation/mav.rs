//! The MAV model's exact zero-order-hold discretisation against a fine-step numerical
//! integration, and the stacked prediction against step-by-step rollout.

use humanflow_navigation::mav::{MavModel, MavParams, NU, NX};

fn rk4(m: &MavModel, x: &[f64], u: &[f64], t: f64, steps: usize) -> Vec<f64> {
    let h = t / steps as f64;
    let mut x = x.to_vec();
    for _ in 0..steps {
        let k1 = m.derivative(&x, u);
        let x2: Vec<f64> = x.iter().zip(&k1).map(|(a, k)| a + 0.5 * h * k).collect();
        let k2 = m.derivative(&x2, u);
        let x3: Vec<f64> = x.iter().zip(&k2).map(|(a, k)| a + 0.5 * h * k).collect();
        let k3 = m.derivative(&x3, u);
        let x4: Vec<f64> = x.iter().zip(&k3).map(|(a, k)| a + h * k).collect();
        let k4 = m.derivative(&x4, u);
        for i in 0..x.len() {
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
    x
}

#[test]
fn exact_discretisation_matches_fine_integration() {
    let m = MavModel::new(MavParams::default());
    let x0 = [0.5, -1.0, 1.2, 0.3, -0.2, 0.1, 0.05, -0.08, 0.4, -0.3];
    let u = [0.7, 0.2, -0.15];
    let exact = m.step(&x0, &u);
    let fine = rk4(&m, &x0, &u, m.params.dt, 20_000);
    for i in 0..NX {
        assert!(
            (exact[i] - fine[i]).abs() < 1e-10,
            "state {i}: {} vs {}",
            exact[i],
            fine[i]
        );
    }
    // The pitch reference tilts the MAV forward and accelerates it along +x; roll along −y.
    let mut x = vec![0.0; NX];
    for _ in 0..30 {
        x = m.step(&x, &[0.0, 0.1, 0.1]);
    }
    assert!(x[0] > 0.0 && x[1] < 0.0 && x[3] > 0.0 && x[4] < 0.0);
    // Steady attitude: θ = b₂/b₁·θʳ.
    let p = m.params.pitch;
    assert!((x[6] - p[1] / p[0] * 0.1).abs() < 1e-4, "{}", x[6]);
}

#[test]
fn stacked_prediction_equals_rollout() {
    let m = MavModel::new(MavParams::default());
    let horizon = 20;
    let (phi, gamma) = m.stacked(horizon);
    assert_eq!(
        (phi.rows, phi.cols, gamma.cols),
        ((horizon + 1) * NX, NX, horizon * NU)
    );
    let x0: Vec<f64> = (0..NX).map(|i| 0.1 * i as f64 - 0.3).collect();
    let u: Vec<f64> = (0..horizon * NU)
        .map(|k| ((k * 7) % 11) as f64 / 11.0 - 0.5)
        .collect();
    let px = phi.apply(&x0);
    let gu = gamma.apply(&u);
    let mut x = x0.clone();
    for k in 0..=horizon {
        for i in 0..NX {
            let stacked = px[k * NX + i] + gu[k * NX + i];
            assert!((stacked - x[i]).abs() < 1e-9, "k {k}, state {i}");
        }
        if k < horizon {
            x = m.step(&x, &u[k * NU..(k + 1) * NU]);
        }
    }
}
