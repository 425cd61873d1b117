//! What the robot knows of the canopy after each scan, and how one scan updates it: the fruit
//! map, its sphere refits, the obstacle Gaussians and each fruit's clearest view so far. The
//! node and the closed-loop trials both run a scan through [`World::observe`], so the trials
//! measure exactly what the node does.

use super::{split_scan_points, BaseDetection, FruitMap, MapParams, MapUpdate};
use crate::infer::refine::{RefineParams, RefineStats, ReturnColour};
use crate::nbv::gaussian::{ObstacleMap, ObstacleParams};
use crate::nbv::occlusion::{FruitTarget, OcclusionField};
use crate::nbv::planner::PlannerFruit;
use nalgebra::Vector3;
use std::collections::HashMap;
use std::time::Instant;

/// One scan's Lidar returns in base_link, with what their colours say (None: no sphere
/// refinement) and the Lidar's origin there.
pub struct ScanReturns<'a> {
    pub xyz: &'a [[f32; 3]],
    pub colour: Option<&'a [ReturnColour]>,
    pub origin: [f64; 3],
}

/// What one scan changed, and what each stage took (ms).
#[derive(Debug, Clone, Default)]
pub struct Observation {
    pub map: MapUpdate,
    /// The map fruits this scan detected, refitted (zero without colours).
    pub refine: RefineStats,
    /// Map fruits merged into an older entry of the same fruit ([`FruitMap::merge_overlapping`]).
    pub merged: usize,
    /// Lidar points in each map fruit in this scan (by fruit id).
    pub fruit_points: HashMap<u32, u32>,
    /// Returns left out of the obstacles beyond `obstacle_range_m`.
    pub beyond_obstacle_range: usize,
    pub map_ms: f64,
    pub refine_ms: f64,
    pub obstacles_ms: f64,
}

pub struct World {
    pub map: FruitMap,
    pub obstacles: ObstacleMap,
    /// The obstacle Gaussians as of the last scan, ready for occlusion queries.
    pub field: OcclusionField,
    /// Per fruit id, the smallest un-normalised occlusion of any view that detected it.
    seen_occlusion: HashMap<u32, f64>,
    /// Per fruit id, the camera positions of the distinct views that detected it.
    seen_from: HashMap<u32, Vec<Vector3<f64>>>,
    cull_sigma: f64,
    /// Points within a fruit's radius plus this belong to it, not to the obstacles (m).
    fruit_margin_m: f64,
    /// Returns farther than this from the Lidar grow no obstacle (`obstacles.max_range_m`;
    /// None: every return does).
    obstacle_range_m: Option<f64>,
}

impl World {
    pub fn new(map: MapParams, obstacles: ObstacleParams, cull_sigma: f64, fruit_margin_m: f64) -> Self {
        World { map: FruitMap::new(map), obstacles: ObstacleMap::new(obstacles), field: OcclusionField::new(Vec::new(), cull_sigma), seen_occlusion: HashMap::new(), seen_from: HashMap::new(), cull_sigma, fruit_margin_m, obstacle_range_m: None }
    }

    /// Returns farther than `range` from the Lidar grow no obstacle (None: every return does).
    pub fn with_obstacle_range(mut self, range: Option<f64>) -> Self {
        self.obstacle_range_m = range;
        self
    }

    /// Forgets the fruit map, the obstacle Gaussians and the fruits' views (a new tree, the
    /// platform moved on); the parameters stay. Returns the fruit entries and Gaussians that went.
    pub fn clear(&mut self) -> (usize, usize) {
        let fruits = self.map.clear();
        let gaussians = self.obstacles.len();
        self.obstacles = ObstacleMap::new(self.obstacles.params.clone());
        self.field = OcclusionField::new(Vec::new(), self.cull_sigma);
        self.seen_occlusion.clear();
        self.seen_from.clear();
        (fruits, gaussians)
    }

    /// The map fruits outside the map's crop box removed, with what the planner kept of them;
    /// returns their ids.
    pub fn remove_outside_crop_box(&mut self) -> Vec<u32> {
        let removed = self.map.remove_outside_crop_box();
        for id in &removed {
            self.seen_occlusion.remove(id);
            self.seen_from.remove(id);
        }
        removed
    }

    /// Gaussians farther than this many standard deviations from a ray are skipped from the
    /// next scan on (`nbv.cull_sigma` changed while running).
    pub fn set_cull_sigma(&mut self, cull_sigma: f64) {
        self.cull_sigma = cull_sigma;
        self.field = OcclusionField::new(self.obstacles.gaussians(), cull_sigma);
    }

    /// One scan: its detections (base_link) join the map, the fruits they matched are refitted
    /// to the returns when `returns.colour` is given, overlapping entries merge, the points off
    /// the fruits grow the obstacle Gaussians, and each detected fruit's occlusion from
    /// `camera` (base_link) and the camera's position (a view of it, unless within 5 cm of one
    /// it has) are remembered for the planner.
    pub fn observe(&mut self, detections: &[BaseDetection], returns: &ScanReturns<'_>, camera: &Vector3<f64>, stamp: u64, refine: &RefineParams) -> Observation {
        let ms = |t: Instant| t.elapsed().as_secs_f64() * 1e3;
        let mut out = Observation::default();
        let t = Instant::now();
        out.map = self.map.update(detections, stamp);
        out.map_ms = ms(t);
        if let Some(colour) = returns.colour {
            let t = Instant::now();
            out.refine = self.map.refine(returns.xyz, colour, returns.origin, stamp, refine);
            out.refine_ms = ms(t);
        }
        let t = Instant::now();
        let merged = self.map.merge_overlapping();
        // The kept entry has had the clearer of the two views.
        for (kept, gone) in &merged {
            if let Some(o) = self.seen_occlusion.remove(gone) {
                let e = self.seen_occlusion.entry(*kept).or_insert(f64::INFINITY);
                *e = e.min(o);
            }
            for camera in self.seen_from.remove(gone).unwrap_or_default() {
                remember_view(self.seen_from.entry(*kept).or_default(), camera);
            }
        }
        // A detection's entry that merged into another is that other one now.
        for id in out.map.fruit_ids.iter_mut().flatten() {
            while let Some((kept, _)) = merged.iter().find(|(_, gone)| gone == id) {
                *id = *kept;
            }
        }
        out.merged = merged.len();
        out.map_ms += ms(t);

        let t = Instant::now();
        let points = returns.xyz.iter().map(|p| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64));
        let (mut obstacle_points, fruit_points) = split_scan_points(points, &self.map, detections, self.fruit_margin_m);
        if let Some(range) = self.obstacle_range_m {
            let origin = Vector3::from(returns.origin);
            let before = obstacle_points.len();
            obstacle_points.retain(|p| (p - origin).norm() <= range);
            out.beyond_obstacle_range = before - obstacle_points.len();
        }
        self.obstacles.add_points(&obstacle_points);
        self.field = OcclusionField::new(self.obstacles.gaussians(), self.cull_sigma);
        out.fruit_points = fruit_points;
        for f in self.map.fruits.iter().filter(|f| f.last_seen == stamp) {
            let raw = self.field.raw_occlusion(camera, &FruitTarget { center: f.center.into(), radius: f.diameter / 2.0 });
            let e = self.seen_occlusion.entry(f.id).or_insert(f64::INFINITY);
            *e = e.min(raw);
            remember_view(self.seen_from.entry(f.id).or_default(), *camera);
        }
        out.obstacles_ms = ms(t);
        out
    }

    /// The map's fruits as the planner takes them, each with its clearest view so far and the
    /// camera positions of its views (the latest 16; after two entries of one fruit merge, the
    /// kept entry's views come first).
    pub fn planner_fruits(&self) -> Vec<PlannerFruit> {
        self.map
            .fruits
            .iter()
            .map(|f| PlannerFruit {
                id: f.id,
                target: FruitTarget { center: f.center.into(), radius: f.diameter / 2.0 },
                seen_occlusion_m: self.seen_occlusion.get(&f.id).copied().unwrap_or(f64::INFINITY),
                sphere_fit: f.sphere_fit,
                seen_from: self.seen_from.get(&f.id).cloned().unwrap_or_default(),
            })
            .collect()
    }
}

/// Camera positions this close (m) are one view: the scans an arm holds a pose for, its jitter.
const SAME_VIEW_M: f64 = 0.05;
/// Views kept per fruit, the latest: a node that runs for hours must not grow without bound,
/// and a fruit seen from this many directions has no new one to offer.
const MAX_VIEWS_PER_FRUIT: usize = 16;

/// Adds `camera` to a fruit's views unless one of them is the same view.
fn remember_view(views: &mut Vec<Vector3<f64>>, camera: Vector3<f64>) {
    if views.iter().all(|v| (v - camera).norm() > SAME_VIEW_M) {
        if views.len() >= MAX_VIEWS_PER_FRUIT {
            views.drain(..=views.len() - MAX_VIEWS_PER_FRUIT);
        }
        views.push(camera);
    }
}
