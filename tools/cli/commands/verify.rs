//! `humanflow verify`: the engine against a golden file of a reference implementation.

use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `verify`.
#[derive(clap::Args)]
pub struct Args {
    /// Engine weights file (.safetensors from tools/export.py).
    weights: PathBuf,
    /// Golden file (.safetensors).
    golden: PathBuf,
    /// Largest relative error allowed: max |engine − reference| / max |reference|.
    #[arg(long, default_value_t = 1e-4)]
    tolerance: f64,
}

/// Run it: exit status 0 when every output is within the tolerance, 1 when one is not, 2 when
/// the check could not run.
pub fn run(a: Args) -> ExitCode {
    let run = || -> humanflow::Result<bool> {
        let gpu = humanflow::Gpu::new()?;
        let w = humanflow::weights::Weights::load(&a.weights)?;
        let g = humanflow::verify::Golden::load(&a.golden)?;
        println!(
            "adapter {}; weights {} ({} tensors); golden groups: {}",
            gpu.adapter_name(),
            a.weights.display(),
            w.len(),
            g.groups().join(", ")
        );
        let t0 = std::time::Instant::now();
        let model = humanflow::HumanFlow::load(&gpu, &w)?;
        let results = humanflow::verify::verify(&gpu, &model, &g)?;
        println!(
            "{:<24} {:>10} {:>12} {:>12}  ",
            "output", "values", "max abs", "relative"
        );
        let mut ok = true;
        for r in &results {
            let pass = r.relative <= a.tolerance;
            ok &= pass;
            println!(
                "{:<24} {:>10} {:>12.3e} {:>12.3e}  {}",
                r.output,
                r.values,
                r.max_abs,
                r.relative,
                if pass { "ok" } else { "FAIL" }
            );
        }
        println!(
            "relative = max |engine − reference| / max |reference|; tolerance {:.0e}; {:.1} s",
            a.tolerance,
            t0.elapsed().as_secs_f64()
        );
        Ok(ok)
    };
    match run() {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => {
            println!("verify FAILED");
            ExitCode::FAILURE
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
