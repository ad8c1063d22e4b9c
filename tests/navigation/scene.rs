//! Scenes: the real PCD scans load, LZF decodes, and the ESDF equals brute-force distances.

use crate::common;

use humanflow::rng::Rng;
use humanflow::scene::grid::{occupancy_from_points, GridSpec};
use humanflow::scene::pcd::{lzf_decompress, read_points};
use humanflow_navigation::esdf::Esdf;

#[test]
fn lzf_literals_and_back_references() {
    // "abcabcabcX": literal "abc" (ctrl 2), back-reference len 6 (ctrl (4<<5) | 0, offset 3-1=2), literal "X".
    let stream = [2u8, b'a', b'b', b'c', 4 << 5, 2, 0, b'X'];
    assert_eq!(lzf_decompress(&stream, 10).unwrap(), b"abcabcabcX");
    assert!(lzf_decompress(&stream, 11)
        .unwrap_err()
        .contains("header says 11"));
    assert!(lzf_decompress(&[4 << 5, 9], 6)
        .unwrap_err()
        .contains("before the start"));
}

#[test]
fn room_scans_load() {
    let Some(dir) = common::data_dir() else {
        return;
    };
    for scan in ["room_scan1.pcd", "room_scan2.pcd"] {
        let pts = read_points(dir.join("scenes").join(scan))
            .unwrap_or_else(|e| panic!("{e}"))
            .points;
        assert!(pts.len() > 100_000, "{scan}: {} points", pts.len());
        assert!(pts.iter().all(|p| p.iter().all(|c| c.is_finite())));
        let mut z: Vec<f32> = pts.iter().map(|p| p[2]).collect();
        z.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let floor = z[z.len() / 50];
        assert!(
            (-1.6..-1.1).contains(&floor),
            "{scan}: floor near {floor} (the data README says −1.35 m)"
        );
    }
}

fn brute(spec: &GridSpec, occ: &[bool], v: [usize; 3]) -> f64 {
    let me = occ[spec.index(v[0], v[1], v[2])];
    let c = spec.centre(v);
    let mut best = f64::INFINITY;
    for i in 0..spec.dims[0] {
        for j in 0..spec.dims[1] {
            for k in 0..spec.dims[2] {
                if occ[spec.index(i, j, k)] != me {
                    let o = spec.centre([i, j, k]);
                    best = best.min(
                        ((c[0] - o[0]).powi(2) + (c[1] - o[1]).powi(2) + (c[2] - o[2]).powi(2))
                            .sqrt(),
                    );
                }
            }
        }
    }
    if me {
        -best
    } else {
        best
    }
}

#[test]
fn esdf_equals_brute_force() {
    let mut rng = Rng::new(
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos() as u64,
    );
    for dims in [[9usize, 8, 7], [13, 5, 11], [1, 6, 4]] {
        let spec = GridSpec {
            origin: [-1.0, 0.5, 0.0],
            voxel: 0.2,
            dims,
        };
        let pts: Vec<[f32; 3]> = (0..25)
            .map(|_| {
                [
                    rng.uniform(-1.0, -1.0 + 0.2 * dims[0] as f32),
                    rng.uniform(0.5, 0.5 + 0.2 * dims[1] as f32),
                    rng.uniform(0.0, 0.2 * dims[2] as f32),
                ]
            })
            .chain(std::iter::once([50.0, 0.0, 0.0]))
            .collect();
        let (occ, outside) = occupancy_from_points(&spec, &pts);
        assert_eq!(outside, 1, "the far point is counted as outside");
        let esdf = Esdf::new(spec, &occ);
        for i in 0..dims[0] {
            for j in 0..dims[1] {
                for k in 0..dims[2] {
                    let want = brute(&spec, &occ, [i, j, k]);
                    let got = esdf.distance[spec.index(i, j, k)];
                    assert!(
                        (got - want).abs() < 1e-9,
                        "{dims:?} voxel ({i},{j},{k}): {got} vs {want}"
                    );
                    let (q, _) = esdf.query(spec.centre([i, j, k]));
                    assert!((q - want).abs() < 1e-9, "query at a centre");
                }
            }
        }
    }
    // The gradient points away from a single obstacle.
    let spec = GridSpec {
        origin: [0.0; 3],
        voxel: 0.1,
        dims: [20, 20, 20],
    };
    let (occ, _) = occupancy_from_points(&spec, &[[1.05, 1.05, 1.05]]);
    let esdf = Esdf::new(spec, &occ);
    let (d, g) = esdf.query([1.55, 1.05, 1.05]);
    assert!(
        (d - 0.5).abs() < 1e-9 && g[0] > 0.9 && g[1].abs() < 1e-6,
        "{d} {g:?}"
    );
}

#[test]
fn ray_cast_occupancy_leaves_space_behind_walls_unknown() {
    use humanflow::scene::occupancy::{Occupancy, OccupancyGrid};
    let spec = GridSpec {
        origin: [-2.0, -2.0, 0.0],
        voxel: 0.125,
        dims: [32, 32, 16],
    };
    let mut g = OccupancyGrid::unknown(spec);
    let wall: Vec<[f64; 3]> = (0..80)
        .flat_map(|j| {
            (0..40).map(move |k| [1.5, -2.0 + 0.05 * j as f64 + 0.01, 0.05 * k as f64 + 0.01])
        })
        .collect();
    g.integrate([0.0, 0.0, 1.0], &wall);
    let at = |p: [f64; 3]| {
        let [i, j, k] = spec.voxel_of(p).unwrap();
        g.cells[spec.index(i, j, k)]
    };
    assert_eq!(at([1.0, 0.0, 1.0]), Occupancy::Free);
    assert_eq!(
        at([0.75, 0.25, 0.75]),
        Occupancy::Free,
        "halfway to the wall point (1.5, 0.5, 0.5)"
    );
    assert_eq!(at([1.55, 0.0, 1.0]), Occupancy::Occupied);
    assert_eq!(at([1.8, 0.0, 1.0]), Occupancy::Unknown, "behind the wall");
    assert_eq!(
        at([-1.5, 0.0, 1.0]),
        Occupancy::Unknown,
        "behind the sensor, no ray went there"
    );
    let v = g.encode(&humanflow::weights::config::OccupancyValues {
        occupied: 1.0,
        unknown: 0.0,
        free: -1.0,
    });
    assert!(v.contains(&1.0) && v.contains(&-1.0) && v.contains(&0.0));
}

const CUBE_OBJ: &str = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n\
f 1 2 3 4\nf 5 8 7 6\nf 1 5 6 2\nf 2 6 7 3\nf 3 7 8 4\nf 4 8 5 1\n";

#[test]
fn meshes_load_and_parry_measures_distances() {
    use humanflow::scene::mesh::Mesh;
    use parry3d::query::PointQuery;
    // parry3d's exact point-mesh distance, the reference the sampled surface is held to.
    let trimesh = |m: &Mesh| {
        let v = m
            .vertices
            .iter()
            .map(|p| parry3d::math::Vector::new(p[0], p[1], p[2]))
            .collect();
        parry3d::shape::TriMesh::new(v, m.triangles.clone()).unwrap()
    };
    let distance_to = |tm: &parry3d::shape::TriMesh, p: [f32; 3]| {
        tm.distance_to_local_point(parry3d::math::Vector::new(p[0], p[1], p[2]), false)
    };
    let obj = Mesh::parse_obj(CUBE_OBJ).unwrap();
    assert_eq!((obj.vertices.len(), obj.triangles.len()), (8, 12));
    // The same cube as PLY, ascii and binary little-endian.
    let mut ascii = String::from("ply\nformat ascii 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\nelement face 6\nproperty list uchar int vertex_indices\nend_header\n");
    for v in &obj.vertices {
        ascii += &format!("{} {} {}\n", v[0], v[1], v[2]);
    }
    let quads: [[i32; 4]; 6] = [
        [0, 1, 2, 3],
        [4, 7, 6, 5],
        [0, 4, 5, 1],
        [1, 5, 6, 2],
        [2, 6, 7, 3],
        [3, 7, 4, 0],
    ];
    for q in quads {
        ascii += &format!("4 {} {} {} {}\n", q[0], q[1], q[2], q[3]);
    }
    let ply = Mesh::parse_ply(ascii.as_bytes()).unwrap();
    assert_eq!(ply.vertices, obj.vertices);
    assert_eq!(ply.triangles.len(), 12);
    let mut bin = b"ply\nformat binary_little_endian 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\nelement face 6\nproperty list uchar int vertex_indices\nend_header\n".to_vec();
    for v in &obj.vertices {
        for c in v {
            bin.extend(c.to_le_bytes());
        }
    }
    for q in quads {
        bin.push(4);
        for i in q {
            bin.extend(i.to_le_bytes()); // i32: the PLY says `int`
        }
    }
    let plyb = Mesh::parse_ply(&bin).unwrap();
    assert_eq!(plyb.vertices, obj.vertices);
    assert_eq!(plyb.triangles, ply.triangles);
    let tm = trimesh(&obj);
    assert!((distance_to(&tm, [2.0, 0.5, 0.5]) - 1.0).abs() < 1e-6);
    assert!((distance_to(&tm, [2.0, 2.0, 0.5]) - 2f32.sqrt()).abs() < 1e-6);
    // The ESDF of the sampled surface agrees with parry's exact distances within a voxel.
    let spec = GridSpec {
        origin: [-1.0, -1.0, -1.0],
        voxel: 0.1,
        dims: [30, 30, 30],
    };
    let (occ, outside) = occupancy_from_points(&spec, &obj.sample_surface(0.05).unwrap());
    assert_eq!(outside, 0);
    let esdf = Esdf::new(spec, &occ);
    for p in [[1.6, 0.5, 0.5], [-0.5, -0.5, 0.3], [0.5, 1.7, 1.4]] {
        let exact = distance_to(&tm, [p[0] as f32, p[1] as f32, p[2] as f32]) as f64;
        let (d, _) = esdf.query(p);
        assert!((d - exact).abs() < 0.15, "{p:?}: ESDF {d} vs exact {exact}");
    }
    assert!(Mesh::parse_obj("v 0 0 0\nf 1 2 3\n")
        .unwrap_err()
        .contains("line 2"));
}
