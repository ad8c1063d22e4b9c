//! `humanflow render`: pictures of truth, observation and prediction for windows of the user's files.

use super::*;

/// Arguments of the subcommand.
#[derive(clap::Args)]
pub(crate) struct Args {
    /// Folder of clips.
    #[arg(long)]
    pub(crate) data: std::path::PathBuf,
    /// The clip, relative to --data; without it, --data is a motion file or a folder of
    /// them (any mix of .bvh, .bvh.gz, .npy, .npz), each drawn in turn.
    #[arg(long)]
    pub(crate) clip: Option<String>,
    /// First frame (10 fps) of the 48-frame window.
    #[arg(long, default_value_t = 0)]
    pub(crate) start: usize,
    /// occ-l, occ-10 or forecast.
    #[arg(long, default_value = "occ-10")]
    pub(crate) protocol: String,
    /// Observed frames for forecast.
    #[arg(long, default_value_t = 24)]
    pub(crate) observed: usize,
    /// Noise level.
    #[arg(long, default_value_t = 3.0)]
    pub(crate) noise: f64,
    /// Seed of mask and noise.
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Engine weights; without them a baseline is drawn (linear for tracking, constant
    /// velocity for forecasting).
    #[arg(long)]
    pub(crate) weights: Option<std::path::PathBuf>,
    /// Samples drawn from the model.
    #[arg(long, default_value_t = 3)]
    pub(crate) samples: usize,
    /// Split file: the mean pose when no --weights are given (with weights, theirs).
    #[arg(long, default_value = "weights/splits/bandai.json")]
    pub(crate) split: std::path::PathBuf,
    /// Frame rate of .npy files (and .npz files without an fps entry).
    #[arg(long, default_value_t = 30.0)]
    pub(crate) fps: f64,
    /// Output folder.
    #[arg(short, long, default_value = "out/render")]
    pub(crate) output: std::path::PathBuf,
}

/// Run it.
pub(crate) fn run(a: Args) -> CliResult {
    render(
        &a.data,
        a.clip.as_deref(),
        a.start,
        &a.protocol,
        a.observed,
        a.noise,
        a.seed,
        a.weights.as_deref(),
        a.samples,
        &a.split,
        a.fps,
        &a.output,
    )
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn render(
    data: &std::path::Path,
    clip: Option<&str>,
    start: usize,
    protocol: &str,
    observed: usize,
    noise: f64,
    seed: u64,
    weights: Option<&std::path::Path>,
    samples: usize,
    split_file: &std::path::Path,
    fps: f64,
    output: &std::path::Path,
) -> CliResult {
    use humanflow_lab::eval::EvalClip;
    let protocol_p = checked_protocol(protocol, observed, noise, samples)?;
    let map = humanflow::motion::skeleton::JointMap::bandai();
    let files = match clip {
        Some(c) => vec![data.join(c)],
        None => humanflow::motion::input::find_motion_files(data)?,
    };
    if files.is_empty() {
        return Err(format!("{}: no motion file found", data.display()).into());
    }
    // The mean pose of the observation: the weights' (SPEC §1), else the split's.
    let wf = weights.map(load_weights).transpose()?;
    let mut model = match &wf {
        Some(wf) => Some(model_method(wf, samples, seed)?),
        None => None,
    };
    let mean: humanflow::motion::window::Frame = match weights.zip(wf.as_ref()) {
        Some((w, wf)) => weights_mean_pose(wf, w)?,
        None => humanflow_lab::split::Split::load(split_file)?.1,
    };
    let weights_tag = weights
        .and_then(provenance::sha256_file)
        .map_or("baseline".to_string(), |h| format!("w{}", &h[..8]));
    for_each_file(&files, "drawn", |f| {
        let label = output_label(data, f);
        let m = humanflow::motion::input::load_motion(f, &map, fps)?;
        render_one(
            &EvalClip::from_input(m),
            &label,
            RenderWindow {
                start,
                protocol: protocol_p,
                noise,
                seed,
                mean: &mean,
            },
            model.as_mut(),
            &weights_tag,
            output,
        )
    })
}

/// The window to draw and how it is corrupted.
struct RenderWindow<'a> {
    start: usize,
    protocol: humanflow_lab::protocol::Protocol,
    noise: f64,
    seed: u64,
    mean: &'a humanflow::motion::window::Frame,
}

fn render_one(
    c: &humanflow_lab::eval::EvalClip,
    label: &str,
    w: RenderWindow,
    model: Option<&mut humanflow::tracking::TrackingMethod>,
    weights_tag: &str,
    output: &std::path::Path,
) -> CliResult {
    use humanflow::motion::window::{build_observation, Frame, WINDOW};
    use humanflow_lab::baselines::Baseline;
    use humanflow_lab::eval::Method;
    use humanflow_lab::render::{panel, strip, write_gif, Scene};
    let RenderWindow {
        start,
        protocol,
        noise,
        seed,
        mean,
    } = w;
    if start + WINDOW > c.frames() {
        return Err(format!(
            "{}: {} frames at 10 fps, no 48-frame window starts at {start}",
            c.file(),
            c.frames()
        )
        .into());
    }
    if !c.complete(start..start + WINDOW) {
        return Err(format!(
            "{}: the file leaves joints unobserved in frames {start}..{}, so there is no ground truth to draw the protocol against",
            c.file(),
            start + WINDOW
        ).into());
    }
    let (clean, noisy) = c.clean_and_noisy(noise, seed)?;
    let (gt, obs) = (&clean[start..start + WINDOW], &noisy[start..start + WINDOW]);
    let (visible, t_obs) = protocol.visibility(WINDOW, seed);
    let observation = build_observation(obs, &visible, t_obs, mean)?;
    let with_model = model.is_some();
    let predicted: Vec<Vec<Frame>> = if let Some(m) = model {
        m.predict(&humanflow_lab::eval::WindowInput {
            observed: obs,
            visible: &visible,
            t_obs,
            observation: &observation,
            scene: None,
        })?
    } else {
        // Tracking: linear interpolation; forecasting: constant velocity (per-joint linear
        // extrapolation over 24 frames flies apart).
        let b = if t_obs < WINDOW {
            Baseline::ConstantVelocity
        } else {
            Baseline::Linear
        };
        vec![b.predict(obs, &visible, t_obs, &observation.transform, mean)]
    };
    let tr = &observation.transform;
    let canon = |f: &Frame| tr.frame_to_canonical(f);
    let frame_panel = |k: usize| {
        let truth = canon(&gt[k]);
        let o = canon(&obs[k]);
        let vis = observation.visible[k];
        let preds: Vec<Frame> = predicted.iter().map(|p| canon(&p[k])).collect();
        let scene = Scene {
            truth: Some(&truth),
            observed: Some((&o, &vis)),
            predicted: &preds,
            points: &[],
        };
        let label = format!("t={}{}", k, if k >= t_obs { "*" } else { "" });
        panel(&scene, [truth[0][0], truth[0][1]], &label)
    };
    std::fs::create_dir_all(output).map_err(|e| format!("{}: {e}", output.display()))?;
    let base = label;
    let tag = match protocol {
        humanflow_lab::protocol::Protocol::OccL => "occ-l".to_string(),
        humanflow_lab::protocol::Protocol::Occ10 => "occ-10".to_string(),
        humanflow_lab::protocol::Protocol::Forecast { observed } => {
            format!("forecast{observed}")
        }
    };
    let stem = format!("{base}_{start}_{tag}_noise{noise}_seed{seed}_{weights_tag}");
    let keys: Vec<usize> = (0..WINDOW)
        .step_by(8)
        .chain(std::iter::once(WINDOW - 1))
        .collect();
    let png = output.join(format!("{stem}.png"));
    strip(&keys.iter().map(|&k| frame_panel(k)).collect::<Vec<_>>())
        .save(&png)
        .map_err(|e| format!("{}: {e}", png.display()))?;
    let gif = output.join(format!("{stem}.gif"));
    write_gif(&gif, (0..WINDOW).map(frame_panel).collect(), 10)
        .map_err(|e| format!("{}: {e}", gif.display()))?;
    println!(
        "wrote {} and {} ({}; grey truth, blue observed, red {})",
        png.display(),
        gif.display(),
        protocol.name(),
        if with_model {
            "model samples"
        } else if t_obs < WINDOW {
            "constant-velocity baseline"
        } else {
            "linear baseline"
        }
    );
    Ok(())
}
