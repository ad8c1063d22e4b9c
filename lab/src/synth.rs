//! Scenes built around real motion, for training and evaluation when no paired human–scene
//! capture exists: the floor, walls and furniture-sized boxes placed near the motion but
//! outside its swept volume, or a real room scan placed so that the motion stays in free space;
//! and what a sensor (the MAV's camera) at a pose near the human sees of it: the nearest
//! surface point per viewing direction, so that space behind furniture and walls stays unknown
//! after ray casting ([`humanflow::scene::occupancy`]).
//!
//! Everything is in the motion's world frame (metres, z up, floor at z = 0) and a pure function
//! of a seed.

use humanflow::motion::window::Frame;

use humanflow::rng::Rng;

/// The salt of the lab's random streams ([`Rng::salted`]): scenes, bodies and corruptions drawn
/// from one seed are the same everywhere and unrelated to the kernels' test data.
pub const SALT: u64 = 0x5DEE_CE66_D1CE_4E5B;

/// An upright box (yawed about z), standing on the floor: furniture or a wall.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UprightBox {
    /// Centre of the footprint, world x, y.
    pub centre: [f64; 2],
    /// Half extents along the box's own x, y.
    pub half: [f64; 2],
    /// Height above the floor.
    pub height: f64,
    /// Rotation about z, radians.
    pub yaw: f64,
}

impl UprightBox {
    /// Distance from a point to the box (0 inside).
    pub fn distance(&self, p: [f64; 3]) -> f64 {
        let (s, c) = self.yaw.sin_cos();
        let (dx, dy) = (p[0] - self.centre[0], p[1] - self.centre[1]);
        let local = [c * dx + s * dy, -s * dx + c * dy];
        let ex = (local[0].abs() - self.half[0]).max(0.0);
        let ey = (local[1].abs() - self.half[1]).max(0.0);
        let ez = if p[2] > self.height {
            p[2] - self.height
        } else if p[2] < 0.0 {
            -p[2]
        } else {
            0.0
        };
        (ex * ex + ey * ey + ez * ez).sqrt()
    }

    /// Points on the visible faces (sides and top; the bottom rests on the floor), `spacing`
    /// apart.
    pub fn surface(&self, spacing: f64, out: &mut Vec<[f64; 3]>) {
        let (s, c) = self.yaw.sin_cos();
        let world = |x: f64, y: f64, z: f64| {
            [
                self.centre[0] + c * x - s * y,
                self.centre[1] + s * x + c * y,
                z,
            ]
        };
        let steps = |len: f64| ((len / spacing).ceil() as usize).max(1);
        let [hx, hy] = self.half;
        let (nx, ny, nz) = (steps(2.0 * hx), steps(2.0 * hy), steps(self.height));
        for i in 0..=nx {
            let x = -hx + 2.0 * hx * i as f64 / nx as f64;
            for k in 0..=nz {
                let z = self.height * k as f64 / nz as f64;
                out.push(world(x, -hy, z));
                out.push(world(x, hy, z));
            }
            for j in 0..=ny {
                let y = -hy + 2.0 * hy * j as f64 / ny as f64;
                out.push(world(x, y, self.height));
            }
        }
        for j in 0..=ny {
            let y = -hy + 2.0 * hy * j as f64 / ny as f64;
            for k in 0..=nz {
                let z = self.height * k as f64 / nz as f64;
                out.push(world(-hx, y, z));
                out.push(world(hx, y, z));
            }
        }
    }
}

/// A scene in the world frame: surface points (floor included) and the obstacles they came
/// from, with the sensor pose a scan would be taken from.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Every surface point, metres, world frame.
    pub points: Vec<[f64; 3]>,
    /// How many of `points` (from the start) are the floor.
    pub floor_points: usize,
    /// Boxes (empty for a placed room scan).
    pub boxes: Vec<UprightBox>,
    /// Where the sensor sees it from.
    pub sensor: [f64; 3],
    /// What the scene is: "boxes", "room:NAME" or "floor".
    pub kind: String,
}

impl Scene {
    /// The smallest distance from any joint of `frames` to an obstacle point (the floor left
    /// out); infinity for a bare floor.
    pub fn clearance(&self, frames: &[Frame]) -> f64 {
        let mut best = f64::INFINITY;
        for b in &self.boxes {
            for f in frames {
                for p in f {
                    best = best.min(b.distance(*p));
                }
            }
        }
        if self.boxes.is_empty() {
            for q in &self.points[self.floor_points..] {
                for f in frames.iter().step_by(4) {
                    for p in f {
                        let d =
                            (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
                        best = best.min(d.sqrt());
                    }
                }
            }
        }
        best
    }

    /// What a sensor at `self.sensor` sees: the nearest point per viewing direction (bins of
    /// `bin_deg` degrees in azimuth and elevation), so that surfaces hide what is behind them.
    pub fn visible_points(&self, bin_deg: f64) -> Vec<[f64; 3]> {
        let bins_az = (360.0 / bin_deg).ceil() as usize;
        let bins_el = (180.0 / bin_deg).ceil() as usize;
        let mut nearest: Vec<(f64, usize)> = vec![(f64::INFINITY, usize::MAX); bins_az * bins_el];
        let s = self.sensor;
        for (i, p) in self.points.iter().enumerate() {
            let d = [p[0] - s[0], p[1] - s[1], p[2] - s[2]];
            let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            if r < 1e-6 {
                continue;
            }
            let az = d[1].atan2(d[0]).to_degrees() + 180.0;
            let el = (d[2] / r).clamp(-1.0, 1.0).asin().to_degrees() + 90.0;
            let a = ((az / bin_deg) as usize).min(bins_az - 1);
            let e = ((el / bin_deg) as usize).min(bins_el - 1);
            let cell = &mut nearest[a * bins_el + e];
            if r < cell.0 {
                *cell = (r, i);
            }
        }
        nearest
            .into_iter()
            .filter(|c| c.1 != usize::MAX)
            .map(|c| self.points[c.1])
            .collect()
    }
}

/// A real scan to place around motion: its points with the floor moved to z = 0, and its
/// obstacles (points above the floor) binned on a 2D grid for clearance tests.
#[derive(Debug, Clone)]
pub struct RoomScan {
    /// Name (for the scene's `kind`).
    pub name: String,
    /// Points, floor at z = 0, sensor at (0, 0, sensor_height).
    pub points: Vec<[f64; 3]>,
    /// Height of the scan's sensor above its floor.
    pub sensor_height: f64,
    occupied: std::collections::HashSet<(i64, i64)>,
    bounds: [f64; 4],
}

const CELL: f64 = 0.1;

impl RoomScan {
    /// From a scan's points (sensor at the origin): the floor is the 2nd percentile of z;
    /// points between 0.1 m and 2.2 m above it are obstacles.
    pub fn new(name: &str, points: &[[f32; 3]]) -> Option<Self> {
        let mut zs: Vec<f64> = points
            .iter()
            .filter(|p| p.iter().all(|c| c.is_finite()))
            .map(|p| p[2] as f64)
            .collect();
        if zs.len() < 100 {
            return None;
        }
        zs.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let floor = zs[zs.len() / 50];
        let pts: Vec<[f64; 3]> = points
            .iter()
            .filter(|p| p.iter().all(|c| c.is_finite()))
            .map(|p| [p[0] as f64, p[1] as f64, p[2] as f64 - floor])
            .filter(|p| p[2] > -0.05)
            .collect();
        let mut occupied = std::collections::HashSet::new();
        let mut bounds = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        for p in &pts {
            bounds[0] = bounds[0].min(p[0]);
            bounds[1] = bounds[1].min(p[1]);
            bounds[2] = bounds[2].max(p[0]);
            bounds[3] = bounds[3].max(p[1]);
            if p[2] > 0.1 && p[2] < 2.2 {
                occupied.insert(((p[0] / CELL).floor() as i64, (p[1] / CELL).floor() as i64));
            }
        }
        Some(RoomScan {
            name: name.to_string(),
            points: pts,
            sensor_height: -floor,
            occupied,
            bounds,
        })
    }

    fn clear(&self, x: f64, y: f64, radius: f64) -> bool {
        let r = (radius / CELL).ceil() as i64;
        let (cx, cy) = ((x / CELL).floor() as i64, (y / CELL).floor() as i64);
        for dx in -r..=r {
            for dy in -r..=r {
                if self.occupied.contains(&(cx + dx, cy + dy)) {
                    return false;
                }
            }
        }
        true
    }
}

/// How scenes are made.
#[derive(Debug, Clone, Copy)]
pub struct SceneSettings {
    /// Smallest distance between a joint of the motion and an obstacle.
    pub clearance: f64,
    /// Probability of a placed room scan (when scans are given) instead of boxes.
    pub p_room: f64,
    /// Spacing of surface points.
    pub spacing: f64,
    /// Half width of the floor square around the motion.
    pub floor_half: f64,
}

impl Default for SceneSettings {
    fn default() -> Self {
        SceneSettings {
            clearance: 0.25,
            p_room: 0.3,
            spacing: 0.05,
            floor_half: 4.0,
        }
    }
}

fn footprint_centre(frames: &[Frame]) -> [f64; 2] {
    let n = frames.len().max(1) as f64;
    let sx: f64 = frames.iter().map(|f| f[0][0]).sum();
    let sy: f64 = frames.iter().map(|f| f[0][1]).sum();
    [sx / n, sy / n]
}

fn box_clear(b: &UprightBox, frames: &[Frame], clearance: f64) -> bool {
    frames
        .iter()
        .all(|f| f.iter().all(|p| b.distance(*p) >= clearance))
}

/// A scene around `frames` (a window of world-frame motion): a placed room scan with
/// probability `p_room` when `rooms` is not empty, else walls and boxes; the sensor 2–4 m from
/// the human at 1–2 m height, outside every obstacle.
///
/// # Panics
/// When `frames` is empty (a window always has frames).
pub fn scene_around(
    frames: &[Frame],
    rooms: &[RoomScan],
    settings: &SceneSettings,
    seed: u64,
) -> Scene {
    assert!(!frames.is_empty(), "scene_around needs at least one frame");
    let mut rng = Rng::salted(seed, SALT);
    let centre = footprint_centre(frames);
    if !rooms.is_empty() && rng.chance(settings.p_room) {
        let room = &rooms[rng.below(rooms.len())];
        if let Some(scene) = place_room(frames, room, settings, &mut rng) {
            return scene;
        }
    }
    let mut points = Vec::new();
    let h = settings.floor_half;
    let n = (2.0 * h / settings.spacing).ceil() as usize;
    for i in 0..=n {
        for j in 0..=n {
            points.push([
                centre[0] - h + 2.0 * h * i as f64 / n as f64,
                centre[1] - h + 2.0 * h * j as f64 / n as f64,
                0.0,
            ]);
        }
    }
    let floor_points = points.len();
    let mut boxes = Vec::new();
    let walls = rng.below(3);
    let furniture = rng.below(6);
    let mut tries = 0;
    while boxes.len() < walls + furniture && tries < 200 {
        tries += 1;
        let is_wall = boxes.len() < walls;
        let anchor = frames[rng.below(frames.len())][0];
        let dir = rng.range(0.0, std::f64::consts::TAU);
        let dist = rng.range(0.4, 2.5);
        let b = if is_wall {
            UprightBox {
                centre: [anchor[0] + dist * dir.cos(), anchor[1] + dist * dir.sin()],
                half: [0.06, rng.range(1.5, 4.0)],
                height: rng.range(2.2, 3.0),
                yaw: dir + rng.range(-0.3, 0.3),
            }
        } else {
            let tall = rng.chance(0.25);
            UprightBox {
                centre: [anchor[0] + dist * dir.cos(), anchor[1] + dist * dir.sin()],
                half: [rng.range(0.15, 0.8), rng.range(0.15, 0.6)],
                height: if tall {
                    rng.range(1.2, 2.1)
                } else {
                    rng.range(0.4, 1.1)
                },
                yaw: rng.range(0.0, std::f64::consts::PI),
            }
        };
        if box_clear(&b, frames, settings.clearance) {
            boxes.push(b);
        }
    }
    for b in &boxes {
        b.surface(settings.spacing, &mut points);
    }
    let sensor = sensor_pose(frames, &mut rng, |p| {
        boxes.iter().all(|b| b.distance(p) > 0.3)
    });
    Scene {
        points,
        floor_points,
        kind: if boxes.is_empty() { "floor" } else { "boxes" }.into(),
        boxes,
        sensor,
    }
}

fn sensor_pose(frames: &[Frame], rng: &mut Rng, free: impl Fn([f64; 3]) -> bool) -> [f64; 3] {
    let last = frames[frames.len() - 1][0];
    let mut p = [last[0] + 3.0, last[1], 1.5];
    for _ in 0..50 {
        let a = rng.range(0.0, std::f64::consts::TAU);
        let r = rng.range(2.0, 4.0);
        let q = [
            last[0] + r * a.cos(),
            last[1] + r * a.sin(),
            rng.range(1.0, 2.0),
        ];
        if free(q) {
            p = q;
            break;
        }
    }
    p
}

/// Where a scan sits in the motion's world frame: `p_world = Rz(yaw)·p_file + offset`
/// (the offset's z moves the scan's floor to z = 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanPlacement {
    /// Rotation about z, radians.
    pub yaw: f64,
    /// Translation, metres.
    pub offset: [f64; 3],
}

impl ScanPlacement {
    /// A point of the scan file in the world frame.
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let (s, c) = self.yaw.sin_cos();
        [
            c * p[0] - s * p[1] + self.offset[0],
            s * p[0] + c * p[1] + self.offset[1],
            p[2] + self.offset[2],
        ]
    }
}

impl RoomScan {
    /// A placement of this scan around `frames` (world-frame motion) such that every joint
    /// stays `settings.clearance` from the scan's obstacles and inside its extent; `None`
    /// when 60 random tries find none.
    pub fn place_around(
        &self,
        frames: &[Frame],
        settings: &SceneSettings,
        seed: u64,
    ) -> Option<ScanPlacement> {
        place(frames, self, settings, &mut Rng::salted(seed, SALT))
    }
}

fn place(
    frames: &[Frame],
    room: &RoomScan,
    settings: &SceneSettings,
    rng: &mut Rng,
) -> Option<ScanPlacement> {
    let centre = footprint_centre(frames);
    for _ in 0..60 {
        let yaw = rng.range(0.0, std::f64::consts::TAU);
        let at = [
            rng.range(room.bounds[0], room.bounds[2]),
            rng.range(room.bounds[1], room.bounds[3]),
        ];
        let (s, c) = yaw.sin_cos();
        // Motion → room: rotate about the footprint centre by yaw, then move it to `at`.
        let to_room = |p: [f64; 3]| {
            let (x, y) = (p[0] - centre[0], p[1] - centre[1]);
            [at[0] + c * x - s * y, at[1] + s * x + c * y, p[2]]
        };
        let ok = frames.iter().step_by(2).all(|f| {
            f.iter().all(|p| {
                let q = to_room(*p);
                q[0] > room.bounds[0] + 0.3
                    && q[0] < room.bounds[2] - 0.3
                    && q[1] > room.bounds[1] + 0.3
                    && q[1] < room.bounds[3] - 0.3
                    && room.clear(q[0], q[1], settings.clearance + CELL)
            })
        });
        if !ok {
            continue;
        }
        // Room → world: rotate by −yaw about `at`, move `at` to the centre; the file's floor
        // is at −sensor_height.
        let (s2, c2) = (-yaw).sin_cos();
        return Some(ScanPlacement {
            yaw: -yaw,
            offset: [
                centre[0] - (c2 * at[0] - s2 * at[1]),
                centre[1] - (s2 * at[0] + c2 * at[1]),
                room.sensor_height,
            ],
        });
    }
    None
}

fn place_room(
    frames: &[Frame],
    room: &RoomScan,
    settings: &SceneSettings,
    rng: &mut Rng,
) -> Option<Scene> {
    let placement = place(frames, room, settings, rng)?;
    // The room's points are floor-shifted already: apply the placement's rotation and x, y.
    let flat = ScanPlacement {
        offset: [placement.offset[0], placement.offset[1], 0.0],
        ..placement
    };
    let mut floor = Vec::new();
    let mut rest = Vec::new();
    for q in &room.points {
        let p = flat.apply(*q);
        if q[2] < 0.05 {
            floor.push(p);
        } else {
            rest.push(p);
        }
    }
    let floor_points = floor.len();
    floor.extend(rest);
    Some(Scene {
        points: floor,
        floor_points,
        boxes: Vec::new(),
        sensor: flat.apply([0.0, 0.0, room.sensor_height]),
        kind: format!("room:{}", room.name),
    })
}
