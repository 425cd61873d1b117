//! Procedural apple trees (seeded, deterministic). Positions are in `base_link`: the UR5
//! base at the origin, z up, the tree in front of the robot along +x.

use nalgebra::{Matrix3, Point3, Rotation3, Unit, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::world::{Kind, Primitive, Shape, World};

/// The scene controls. Every field has a default; a JSON file given to `ff3d sim --scene`
/// may set any subset. Unknown fields are errors.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SceneConfig {
    /// Number of apples on the tree (9–40 in the paper's trials).
    pub apples: usize,
    /// Number of leaves.
    pub leaves: usize,
    /// Fraction of apples that get a cluster of leaves right in front of them.
    pub heavy_occlusion_share: f64,
    /// Apple diameters are uniform in this range (m).
    pub apple_diameter_m: [f64; 2],
    /// Relative frequency of red, yellow-green and bicoloured apples.
    pub apple_colour_weights: [f64; 3],
    /// Add a short stem on top of each apple.
    pub stems: bool,
    /// Trunk position along base x (m); the tree stands at y = 0.
    pub tree_x_m: f64,
    /// Canopy semi-axes (x: depth towards the robot, y: along the row, z: height), m.
    pub canopy_radii_m: [f64; 3],
    /// Height of the canopy centre in the base frame (m).
    pub canopy_centre_z_m: f64,
    /// Height of the ground in the base frame (m); the robot stands on a platform.
    pub ground_z_m: f64,
    /// Add a tree on each side along the row (no apples: clutter only).
    pub neighbour_trees: bool,
    /// Add a horizontal trellis wire through the canopy.
    pub trellis_wire: bool,
    /// Leaf colours (sRGB), picked at random per leaf.
    pub leaf_greens: Vec<[u8; 3]>,
    /// Direction towards the sun (base frame, need not be unit).
    pub sun_direction: [f64; 3],
    /// Ambient share of the lighting, 0..1.
    pub ambient: f64,
    /// Per-image exposure varies uniformly by ± this fraction.
    pub exposure_jitter: f64,
}

impl Default for SceneConfig {
    fn default() -> Self {
        SceneConfig {
            apples: 9,
            leaves: 1400,
            heavy_occlusion_share: 0.3,
            apple_diameter_m: [0.060, 0.095],
            apple_colour_weights: [0.5, 0.2, 0.3],
            stems: true,
            tree_x_m: 1.05,
            canopy_radii_m: [0.20, 0.45, 0.36],
            canopy_centre_z_m: 0.30,
            ground_z_m: -0.75,
            neighbour_trees: false,
            trellis_wire: true,
            leaf_greens: vec![[58, 110, 40], [74, 128, 52], [46, 92, 36], [92, 140, 60], [64, 100, 30]],
            sun_direction: [-0.4, 0.3, 0.85],
            ambient: 0.35,
            exposure_jitter: 0.08,
        }
    }
}

impl SceneConfig {
    pub fn validate(&self) -> Result<(), String> {
        let [lo, hi] = self.apple_diameter_m;
        if !(lo > 0.0 && hi >= lo && hi < 0.3) {
            return Err(format!("apple_diameter_m must be 0 < min <= max < 0.3, got [{lo}, {hi}]"));
        }
        if self.apples > 200 {
            return Err(format!("apples must be at most 200, got {}", self.apples));
        }
        if !(0.0..=1.0).contains(&self.heavy_occlusion_share) || !(0.0..=1.0).contains(&self.ambient) {
            return Err("heavy_occlusion_share and ambient must be within 0..1".into());
        }
        if self.canopy_radii_m.iter().any(|r| !(*r > 0.05 && *r < 3.0)) {
            return Err("canopy_radii_m must be within 0.05..3 m".into());
        }
        if self.leaf_greens.is_empty() || !self.apple_colour_weights.iter().all(|w| *w >= 0.0 && w.is_finite()) || !(self.apple_colour_weights.iter().sum::<f64>() > 0.0 && self.apple_colour_weights.iter().sum::<f64>().is_finite()) {
            return Err(format!("leaf_greens must not be empty and apple_colour_weights must be finite, >= 0 and not all 0, got {:?}", self.apple_colour_weights));
        }
        if self.leaves > 100_000 {
            return Err(format!("leaves must be at most 100000, got {}", self.leaves));
        }
        if !(0.0..1.0).contains(&self.exposure_jitter) {
            return Err(format!("exposure_jitter must be within 0..1 (a share of the exposure), got {}", self.exposure_jitter));
        }
        let placed = [self.tree_x_m, self.canopy_centre_z_m, self.ground_z_m].into_iter().chain(self.sun_direction);
        if !placed.into_iter().all(f64::is_finite) {
            return Err("tree_x_m, canopy_centre_z_m, ground_z_m and sun_direction must be finite".into());
        }
        Ok(())
    }
}

/// An apple as generated: the exact ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct Apple {
    pub centre: Point3<f64>,
    pub radius: f64,
    pub variety: AppleVariety,
    /// Direction of the blush of a bicoloured apple.
    pub blush: Vector3<f64>,
    /// Seed of the apple's texture noise.
    pub noise_seed: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AppleVariety {
    Red,
    YellowGreen,
    Bicoloured,
}

pub struct Scene {
    pub config: SceneConfig,
    pub apples: Vec<Apple>,
    pub world: World,
}

fn unit(v: Vector3<f64>) -> Vector3<f64> {
    v.try_normalize(1e-12).unwrap_or(Vector3::z())
}

fn p32(p: Point3<f64>) -> Point3<f32> {
    p.cast::<f32>()
}

struct Branch {
    a: Point3<f64>,
    b: Point3<f64>,
}

/// A rotation whose third column is `normal`.
fn frame_with_normal(normal: Vector3<f64>, twist: f64) -> Matrix3<f64> {
    let n = Unit::new_normalize(normal);
    let r = Rotation3::rotation_between(&Vector3::z(), &n).unwrap_or_else(|| Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI));
    (r * Rotation3::from_axis_angle(&Vector3::z_axis(), twist)).into_inner()
}

impl Scene {
    /// The world primitive of each apple, indexed as `apples` (`u32::MAX` where an apple has
    /// none, which a generated scene never has).
    pub fn apple_primitives(&self) -> Vec<u32> {
        let mut primitives = vec![u32::MAX; self.apples.len()];
        for (k, p) in self.world.primitives.iter().enumerate() {
            if let Kind::Apple(i) = p.kind {
                if let Some(slot) = primitives.get_mut(i as usize) {
                    *slot = k as u32;
                }
            }
        }
        primitives
    }

    pub fn generate(config: &SceneConfig, seed: u64) -> Result<Scene, String> {
        config.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let c = config;
        let centre = Point3::new(c.tree_x_m, 0.0, c.canopy_centre_z_m);
        let radii = Vector3::from(c.canopy_radii_m);
        let mut prims = Vec::new();
        let mut branches = Vec::new();
        grow_tree(&mut rng, centre, radii, c.ground_z_m, &mut prims, &mut branches);

        // Apples hang below branch points on the robot-facing half of the canopy.
        let mut apples: Vec<Apple> = Vec::new();
        let mut attempts = 0;
        while apples.len() < c.apples && attempts < 20_000 {
            attempts += 1;
            let radius = rng.random_range(c.apple_diameter_m[0]..=c.apple_diameter_m[1]) / 2.0;
            // First hang apples below branch points; when a dense crop no longer fits there,
            // anywhere in the robot-facing shell of the canopy (on a twig we do not model).
            let p = if attempts < 5_000 {
                let br = &branches[rng.random_range(0..branches.len())];
                let at = br.a + (br.b - br.a) * rng.random_range(0.25..1.0);
                let jitter = Vector3::new(rng.random_range(-0.06..0.0), rng.random_range(-0.03..0.03), 0.0);
                at + jitter - Vector3::z() * (radius + 0.012)
            } else {
                let dir = unit(Vector3::new(-rng.random_range(0.1..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)));
                centre + dir.component_mul(&radii) * rng.random_range(0.6..0.95)
            };
            let q = (p - centre).component_div(&radii);
            // In the canopy's outer shell, on the robot's side (x below the trunk).
            if q.norm() > 1.05 || q.norm() < 0.45 || p.x > c.tree_x_m - 0.02 {
                continue;
            }
            if apples.iter().any(|o| (o.centre - p).norm() < o.radius + radius + 0.004) {
                continue;
            }
            if (p.xy() - centre.xy()).norm() < radius + 0.05 {
                continue; // inside the trunk
            }
            let weights = c.apple_colour_weights;
            let pick = rng.random_range(0.0..weights.iter().sum::<f64>());
            let variety = if pick < weights[0] {
                AppleVariety::Red
            } else if pick < weights[0] + weights[1] {
                AppleVariety::YellowGreen
            } else {
                AppleVariety::Bicoloured
            };
            let blush = unit(Vector3::new(rng.random_range(-1.0..0.2), rng.random_range(-1.0..1.0), rng.random_range(-0.2..1.0)));
            apples.push(Apple { centre: p, radius, variety, blush, noise_seed: rng.random() });
        }
        if apples.len() < c.apples {
            return Err(format!("could place only {} of {} apples on this canopy; enlarge canopy_radii_m", apples.len(), c.apples));
        }
        for (i, a) in apples.iter().enumerate() {
            prims.push(Primitive { shape: Shape::Ball { centre: p32(a.centre), radius: a.radius as f32 }, kind: Kind::Apple(i as u32) });
            if c.stems {
                let top = a.centre + Vector3::z() * (a.radius * 0.9);
                let tip = top + unit(Vector3::new(rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3), 1.0)) * 0.018;
                prims.push(Primitive { shape: Shape::Capsule { a: p32(top), b: p32(tip), radius: 0.0018 }, kind: Kind::Stem });
            }
        }

        // Leaves along the branches, never inside an apple.
        let greens = &c.leaf_greens;
        let leaf = |rng: &mut ChaCha8Rng, p: Point3<f64>, outward: Vector3<f64>, prims: &mut Vec<Primitive>| {
            let normal = unit(outward + Vector3::new(rng.random_range(-0.8..0.8), rng.random_range(-0.8..0.8), rng.random_range(-0.3..1.0)));
            let rotation = frame_with_normal(normal, rng.random_range(0.0..std::f64::consts::TAU));
            let len = rng.random_range(0.032..0.048);
            let radii = Vector3::new(len, len * rng.random_range(0.42..0.55), 0.0012);
            let rgb = greens[rng.random_range(0..greens.len())];
            prims.push(Primitive {
                shape: Shape::Ellipsoid { centre: p32(p), rotation: rotation.cast(), radii: radii.cast() },
                kind: Kind::Leaf { rgb },
            });
        };
        let clear_of_apples = |p: &Point3<f64>, margin: f64| apples.iter().all(|a| (a.centre - p).norm() > a.radius + margin);
        let heavy = ((c.apples as f64) * c.heavy_occlusion_share).round() as usize;
        let mut placed = 0;
        // Heavily occluded apples: a cluster of leaves just in front (towards the robot).
        for a in apples.iter().take(heavy) {
            for _ in 0..7 {
                let p = a.centre
                    + Vector3::new(-(a.radius + rng.random_range(0.01..0.04)), rng.random_range(-0.8..0.8) * a.radius, rng.random_range(-0.8..0.8) * a.radius);
                if clear_of_apples(&p, 0.012) {
                    leaf(&mut rng, p, -Vector3::x(), &mut prims);
                    placed += 1;
                }
            }
        }
        let mut tries = 0;
        while placed < c.leaves && tries < c.leaves * 20 {
            tries += 1;
            let br = &branches[rng.random_range(0..branches.len())];
            let at = br.a + (br.b - br.a) * rng.random_range(0.2..1.0);
            let p = at + Vector3::new(rng.random_range(-0.09..0.09), rng.random_range(-0.09..0.09), rng.random_range(-0.07..0.09));
            if (p - centre).component_div(&radii).norm() > 1.08 || !clear_of_apples(&p, 0.012) {
                continue;
            }
            leaf(&mut rng, p, unit(p - centre), &mut prims);
            placed += 1;
        }

        if c.trellis_wire {
            let z = c.canopy_centre_z_m - 0.2;
            let x = c.tree_x_m + 0.03;
            prims.push(Primitive { shape: Shape::Capsule { a: Point3::new(x as f32, -2.5, z as f32), b: Point3::new(x as f32, 2.5, z as f32), radius: 0.002 }, kind: Kind::Wire });
        }
        if c.neighbour_trees {
            for side in [-1.0, 1.0] {
                let nc = Point3::new(c.tree_x_m + rng.random_range(-0.05..0.05), side * (2.0 * radii.y + 0.25), c.canopy_centre_z_m);
                let mut nb = Vec::new();
                grow_tree(&mut rng, nc, radii, c.ground_z_m, &mut prims, &mut nb);
                for _ in 0..c.leaves / 2 {
                    let br = &nb[rng.random_range(0..nb.len())];
                    let p = br.a + (br.b - br.a) * rng.random_range(0.2..1.0) + Vector3::new(rng.random_range(-0.09..0.09), rng.random_range(-0.09..0.09), rng.random_range(-0.07..0.09));
                    if (p - nc).component_div(&radii).norm() <= 1.08 {
                        leaf(&mut rng, p, unit(p - nc), &mut prims);
                    }
                }
            }
        }
        Ok(Scene { config: c.clone(), apples, world: World::new(prims, c.ground_z_m as f32) })
    }
}

/// Trunk, scaffold branches and twigs, as capsules, kept within the canopy.
fn grow_tree(rng: &mut ChaCha8Rng, centre: Point3<f64>, radii: Vector3<f64>, ground_z: f64, prims: &mut Vec<Primitive>, branches: &mut Vec<Branch>) {
    let base = Point3::new(centre.x, centre.y, ground_z);
    let top = Point3::new(centre.x + rng.random_range(-0.02..0.02), centre.y, centre.z + radii.z * 0.75);
    prims.push(Primitive { shape: Shape::Capsule { a: p32(base), b: p32(top), radius: 0.045 }, kind: Kind::Bark });
    branches.push(Branch { a: Point3::new(centre.x, centre.y, centre.z - radii.z * 0.6), b: top });
    let scaffolds = 8;
    for i in 0..scaffolds {
        let h = centre.z - radii.z * 0.75 + radii.z * 1.3 * (i as f64 + rng.random_range(0.0..1.0)) / scaffolds as f64;
        let start = Point3::new(centre.x, centre.y, h);
        // Mostly along the row (±y), some towards and away from the robot.
        let az = if i % 2 == 0 { std::f64::consts::FRAC_PI_2 } else { -std::f64::consts::FRAC_PI_2 } + rng.random_range(-0.9..0.9);
        let dir = unit(Vector3::new(az.cos(), az.sin(), rng.random_range(0.15..0.7)));
        let mut len = rng.random_range(0.3..0.6);
        while len > 0.1 && ((start + dir * len) - centre).component_div(&radii).norm() > 0.95 {
            len *= 0.9;
        }
        let end = start + dir * len;
        let r = rng.random_range(0.012..0.022);
        prims.push(Primitive { shape: Shape::Capsule { a: p32(start), b: p32(end), radius: r as f32 }, kind: Kind::Bark });
        branches.push(Branch { a: start, b: end });
        for _ in 0..3 {
            let s = start + (end - start) * rng.random_range(0.3..0.95);
            let d = unit(dir + Vector3::new(rng.random_range(-0.9..0.9), rng.random_range(-0.9..0.9), rng.random_range(-0.3..0.6)));
            let mut l = rng.random_range(0.1..0.25);
            while l > 0.04 && ((s + d * l) - centre).component_div(&radii).norm() > 1.0 {
                l *= 0.85;
            }
            let e = s + d * l;
            prims.push(Primitive { shape: Shape::Capsule { a: p32(s), b: p32(e), radius: 0.007 }, kind: Kind::Bark });
            branches.push(Branch { a: s, b: e });
        }
    }
}
