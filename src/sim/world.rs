//! The scene as ray-castable primitives in a parry3d BVH (`base_link`, f32).

use nalgebra::{Matrix3, Point3, Vector3};
use parry3d::bounding_volume::Aabb;
use parry3d::math::Isometry;
use parry3d::partitioning::{Bvh, BvhBuildStrategy};
use parry3d::query::{Ray, RayCast};
use parry3d::shape::{Ball, Capsule};

/// What a primitive is, for colour and ground truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kind {
    /// Apple number `i` of the scene's apple list.
    Apple(u32),
    Stem,
    Leaf { rgb: [u8; 3] },
    Bark,
    Wire,
}

#[derive(Debug, Clone)]
pub enum Shape {
    Ball { centre: Point3<f32>, radius: f32 },
    Capsule { a: Point3<f32>, b: Point3<f32>, radius: f32 },
    /// Centre, rotation (columns = principal axes) and semi-axes.
    Ellipsoid { centre: Point3<f32>, rotation: Matrix3<f32>, radii: Vector3<f32> },
}

#[derive(Debug, Clone)]
pub struct Primitive {
    pub shape: Shape,
    pub kind: Kind,
}

/// A ray hit: distance along the (unnormalized) direction, the primitive (`None` for the
/// ground plane), the point and the unit outward normal.
#[derive(Debug, Clone, Copy)]
pub struct Hit {
    pub t: f32,
    pub primitive: Option<u32>,
    pub point: Point3<f32>,
    pub normal: Vector3<f32>,
}

pub struct World {
    pub primitives: Vec<Primitive>,
    pub ground_z: f32,
    bvh: Bvh,
}

impl Shape {
    pub fn aabb(&self) -> Aabb {
        match self {
            Shape::Ball { centre, radius } => Aabb::from_half_extents(*centre, Vector3::repeat(*radius)),
            Shape::Capsule { a, b, radius } => {
                let r = Vector3::repeat(*radius);
                Aabb::new(a.inf(b) - r, a.sup(b) + r)
            }
            Shape::Ellipsoid { centre, rotation, radii } => {
                // Half extent along world axis i: |row i of R·S|.
                let m = rotation * Matrix3::from_diagonal(radii);
                let h = Vector3::new(m.row(0).norm(), m.row(1).norm(), m.row(2).norm());
                Aabb::from_half_extents(*centre, h)
            }
        }
    }

    /// Nearest hit along `ray` within `max_t`, with the outward normal.
    pub fn cast(&self, ray: &Ray, max_t: f32) -> Option<(f32, Vector3<f32>)> {
        match self {
            Shape::Ball { centre, radius } => {
                let hit = Ball::new(*radius).cast_ray_and_get_normal(&Isometry::translation(centre.x, centre.y, centre.z), ray, max_t, false)?;
                Some((hit.time_of_impact, hit.normal))
            }
            Shape::Capsule { a, b, radius } => {
                let hit = Capsule::new(*a, *b, *radius).cast_local_ray_and_get_normal(ray, max_t, false)?;
                Some((hit.time_of_impact, hit.normal))
            }
            Shape::Ellipsoid { centre, rotation, radii } => {
                // Map into the unit-sphere space (t is unchanged: d' is not renormalized) and
                // solve there in f64: leaves are ~1 mm thick, so the mapped ray is long and a
                // f32 quadratic would lose the intersection to cancellation.
                let r = rotation.cast::<f64>();
                let inv_s = Vector3::new(1.0 / radii.x as f64, 1.0 / radii.y as f64, 1.0 / radii.z as f64);
                let o = (r.transpose() * (ray.origin - centre).cast::<f64>()).component_mul(&inv_s);
                let d = (r.transpose() * ray.dir.cast::<f64>()).component_mul(&inv_s);
                let a = d.norm_squared();
                let t_mid = -o.dot(&d) / a;
                // Squared half chord from the point of closest approach (no cancellation).
                let h2 = (1.0 - (o + d * t_mid).norm_squared()) / a;
                if h2 < 0.0 {
                    return None;
                }
                let h = h2.sqrt();
                let t = if t_mid - h >= 0.0 { t_mid - h } else { t_mid + h };
                if t < 0.0 || t > max_t as f64 {
                    return None;
                }
                let n = r * (o + d * t).component_mul(&inv_s);
                Some((t as f32, n.normalize().cast::<f32>()))
            }
        }
    }
}

impl World {
    pub fn new(primitives: Vec<Primitive>, ground_z: f32) -> Self {
        let aabbs: Vec<Aabb> = primitives.iter().map(|p| p.shape.aabb()).collect();
        let bvh = Bvh::from_leaves(BvhBuildStrategy::Binned, &aabbs);
        World { primitives, ground_z, bvh }
    }

    fn ground_hit(&self, ray: &Ray, max_t: f32) -> Option<f32> {
        (ray.dir.z < 0.0).then(|| (self.ground_z - ray.origin.z) / ray.dir.z).filter(|t| *t > 0.0 && *t <= max_t)
    }

    /// Nearest hit along the ray, through the BVH.
    pub fn cast(&self, origin: Point3<f32>, dir: Vector3<f32>, max_t: f32) -> Option<Hit> {
        let ray = Ray::new(origin, dir);
        let max_t = self.ground_hit(&ray, max_t).unwrap_or(max_t);
        let best = self.bvh.cast_ray(&ray, max_t, |leaf, best| {
            self.primitives[leaf as usize].shape.cast(&ray, best).map(|(t, _)| t)
        });
        match best {
            Some((leaf, t)) if t < max_t => {
                let (t, normal) = self.primitives[leaf as usize].shape.cast(&ray, max_t).unwrap_or((t, -dir.normalize()));
                Some(Hit { t, primitive: Some(leaf), point: origin + dir * t, normal })
            }
            _ => self.ground_hit(&ray, max_t + 1e-6).map(|t| Hit { t, primitive: None, point: origin + dir * t, normal: Vector3::z() }),
        }
    }

    /// The same query against every primitive (the brute-force reference for tests and bench).
    pub fn cast_brute_force(&self, origin: Point3<f32>, dir: Vector3<f32>, max_t: f32) -> Option<Hit> {
        let ray = Ray::new(origin, dir);
        let mut best: Option<Hit> = self.ground_hit(&ray, max_t).map(|t| Hit { t, primitive: None, point: origin + dir * t, normal: Vector3::z() });
        for (i, p) in self.primitives.iter().enumerate() {
            let limit = best.map_or(max_t, |b| b.t);
            if let Some((t, normal)) = p.shape.cast(&ray, limit) {
                if t < limit {
                    best = Some(Hit { t, primitive: Some(i as u32), point: origin + dir * t, normal });
                }
            }
        }
        best
    }
}
