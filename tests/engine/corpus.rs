//! The malformed-input corpus (`tests/corpus/`, written by `tests/corpus/make_corpus.py`):
//! every file is refused by its loader with a typed error that names the file and the problem,
//! or (NaN scan points) loaded with the bad points counted. Weights files with hostile configs
//! are made here from the small fixture. The input limit is set to 64 MiB so that the
//! decompression bombs trip it.

use std::path::{Path, PathBuf};

use humanflow::motion::joints_file::JointsFile;
use humanflow::motion::skeleton::JointMap;

fn corpus(name: &str) -> PathBuf {
    humanflow::io::set_max_input_bytes(64 << 20);
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/corpus")
        .join(name)
}

fn expect_err<T: std::fmt::Debug, E: std::fmt::Display>(file: &str, r: Result<T, E>, wanted: &str) {
    match r {
        Ok(v) => panic!("{file}: loaded, expected an error containing {wanted:?}: {v:?}"),
        Err(e) => {
            let msg = e.to_string();
            assert!(
                msg.contains(file),
                "{file}: error does not name the file: {msg}"
            );
            assert!(
                msg.contains(wanted),
                "{file}: error {msg:?} does not say {wanted:?}"
            );
        }
    }
}

#[test]
fn malformed_bvh_files_are_named_errors() {
    for (file, wanted) in [
        ("bvh_frames_zero.bvh", "0 frames"),
        ("bvh_frames_huge.bvh", "`Frames: 1000000000` but only"),
        ("bvh_frame_time_huge.bvh", "frame time 1000000 s must be in"),
        (
            "bvh_channels_overflow.bvh",
            "CHANNELS says 18446744073709551615",
        ),
        (
            "bvh_short_row.bvh",
            "3 values, the hierarchy has 9 channels",
        ),
        ("bvh_nan.bvh", "not finite"),
        ("bvh_bomb.bvh.gz", "input limit"),
    ] {
        let path = corpus(file);
        expect_err(
            file,
            humanflow::motion::bvh::Bvh::load(&path).map(|_| ()),
            wanted,
        );
        // Through the motion loader every command uses, too.
        expect_err(
            file,
            humanflow::motion::input::load_motion(&path, &JointMap::bandai(), 30.0).map(|_| ()),
            wanted,
        );
    }
}

#[test]
fn malformed_joint_arrays_are_named_errors() {
    for (file, wanted) in [
        ("npy_shape_wraps.npy", "overflows"),
        ("npy_shape_huge.npy", "needs 264000000000 bytes"),
        ("npy_fortran.npy", "Fortran-ordered"),
        ("npy_inf.npy", "non-finite"),
        ("npy_header_len_huge.npy", "truncated header"),
        ("npz_fps_tiny.npz", "fps 0.000000001 must be in [1, 10000]"),
        ("npz_mask_shape.npz", "mask.npy has shape [2, 22]"),
        ("npz_bomb.npz", "input limit"),
    ] {
        expect_err(file, JointsFile::load(corpus(file)).map(|_| ()), wanted);
    }
}

#[test]
fn malformed_scans_and_meshes_are_named_errors() {
    for (file, wanted) in [
        (
            "pcd_ascii_short_line.pcd",
            "point 1: 2 values, the header has 3",
        ),
        ("pcd_points_huge.pcd", "needs 12000000000000"),
        ("pcd_lzf_size_huge.pcd", "needs 36"),
        (
            "pcd_undercount.pcd",
            "36 bytes of points, POINTS 2 × 12 bytes needs 24",
        ),
        ("pcd_size_garbage.pcd", "SIZE entry \"x\""),
        (
            "pcd_width_mismatch.pcd",
            "POINTS 2 disagrees with WIDTH × HEIGHT = 5",
        ),
        (
            "ply_element_junk.ply",
            "element junk declares 1000000000000000000 rows but no properties",
        ),
        ("ply_count_huge.ply", "the header declares rows needing"),
        (
            "ply_negative_index.ply",
            "vertex index -1 is not a non-negative integer",
        ),
        ("ply_huge_extent.ply", "the mesh spans too far"),
        ("ply_no_z.ply", "no scalar property z"),
        ("obj_nan_vertex.obj", "vertex 1 is not finite"),
        ("obj_zero_index.obj", "face index 0 names no vertex"),
    ] {
        expect_err(
            file,
            humanflow::scene::load_points(&corpus(file)).map(|c| c.points.len()),
            wanted,
        );
    }
}

#[test]
fn nan_scan_points_are_left_out_and_counted() {
    let c = humanflow::scene::load_points(&corpus("pcd_nan_points.pcd")).unwrap();
    assert_eq!(c.points, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
    assert_eq!(c.non_finite, 1);
    // And a NaN point handed to the grid code directly marks nothing: never voxel (0, 0, 0).
    let spec = humanflow::scene::grid::GridSpec {
        origin: [0.0; 3],
        voxel: 0.5,
        dims: [4, 4, 4],
    };
    let (occ, outside) = humanflow::scene::grid::occupancy_from_points(
        &spec,
        &[[f32::NAN, 0.1, 0.1], [0.1, 0.1, 0.1]],
    );
    assert_eq!(outside, 1);
    assert_eq!(occ.iter().filter(|&&o| o).count(), 1);
    let mut g = humanflow::scene::occupancy::OccupancyGrid::unknown(spec);
    assert_eq!(
        g.integrate([1.0, 1.0, 1.0], &[[f64::NAN, 0.0, 0.0], [0.2, 0.2, 0.2]]),
        1
    );
    assert_eq!(g.integrate([f64::NAN, 1.0, 1.0], &[[0.2, 0.2, 0.2]]), 1);
}

/// An edit of a config.
type Edit = Box<dyn Fn(&mut serde_json::Value)>;

/// The small fixture with its config metadata edited by `edit`.
fn weights_with(edit: impl Fn(&mut serde_json::Value)) -> Vec<u8> {
    let bytes = std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/small/model.safetensors"),
    )
    .unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let meta = header["__metadata__"].as_object_mut().unwrap();
    let mut cfg: serde_json::Value =
        serde_json::from_str(meta["config"].as_str().unwrap()).unwrap();
    edit(&mut cfg);
    meta.insert("config".into(), serde_json::Value::String(cfg.to_string()));
    let mut text = header.to_string();
    while !text.len().is_multiple_of(8) {
        text.push(' ');
    }
    let mut out = (text.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(text.as_bytes());
    out.extend_from_slice(&bytes[8 + n..]);
    out
}

#[test]
fn hostile_configs_are_refused_before_anything_is_sized_by_them() {
    let cases: Vec<(&str, Edit, &str)> = vec![
        (
            "layers 10^9",
            Box::new(|c| c["motion"]["encoder"]["transformer"]["layers"] = 1_000_000_000.into()),
            "motion.encoder.transformer.layers = 1000000000 is outside 1..=64",
        ),
        (
            "eps 0",
            Box::new(|c| c["motion"]["decoder"]["transformer"]["layer_norm_eps"] = 0.0.into()),
            "motion.decoder.transformer.layer_norm_eps = 0 must be in (0, 1)",
        ),
        (
            "negative voxel",
            Box::new(|c| c["motion"]["scene_encoder"]["voxel_size"] = (-0.1).into()),
            "voxel_size = -0.1 must be a positive number of metres",
        ),
        (
            "heads not dividing",
            Box::new(|c| c["motion"]["denoiser"]["transformer"]["heads"] = 7.into()),
            "does not divide into 7 heads",
        ),
        (
            "grid too large",
            Box::new(|c| {
                c["motion"]["scene_encoder"]["grid"] = serde_json::json!([4096, 4096, 4096])
            }),
            "grid.x = 4096 is outside 1..=512",
        ),
        (
            "down blocks 70",
            Box::new(|c| c["motion"]["encoder"]["down_blocks"] = 70.into()),
            "motion.encoder.down_blocks = 70 is outside 0..=8",
        ),
        (
            "window 10^12",
            Box::new(|c| c["motion"]["window"] = 1_000_000_000_000u64.into()),
            "motion.window = 1000000000000 is outside 1..=4096",
        ),
        (
            "unknown key",
            Box::new(|c| c["motion"]["dropout_everywhere"] = true.into()),
            "unknown field `dropout_everywhere`",
        ),
    ];
    for (what, edit, wanted) in cases {
        let bytes = weights_with(edit);
        match humanflow::weights::Weights::from_bytes("hostile.safetensors", &bytes) {
            Ok(_) => panic!("{what}: loaded"),
            Err(e) => {
                let msg = e.to_string();
                assert!(msg.contains(wanted), "{what}: {msg}");
                assert!(msg.contains("hostile.safetensors"), "{what}: {msg}");
            }
        }
    }
}
