//! The global fruit map (paper section 3, Algorithm 1 lines 1–2): each view's detections go
//! to `base_link` by the camera pose and merge with the map by global 3D NMS. Map fruits
//! keep their ids across views and are never removed (only merged into an older entry of the
//! same fruit), so a fruit once seen is not lost because a later view missed it (a leaf
//! moved, the detector scored it low).

use crate::geometry::boxes::{iou, Box3};
use crate::infer::refine::{fit_sphere_views, reach, Neighbour, RefineParams, RefineStats, ReturnColour, ViewRays};
use crate::infer::Detection;
use nalgebra::{Isometry3, Point3, Vector3};
use std::collections::HashMap;

pub mod world;

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum MergeMode {
    /// Keep the more confident estimate (the paper's global NMS).
    Nms,
    /// Average matched estimates, weighted by score × (1 − predicted occlusion).
    Fusion,
}

#[derive(Debug, Clone, PartialEq)]
pub struct MapParams {
    pub merge: MergeMode,
    pub merge_iou: f64,
    /// Fusion weight of a sphere-fitted detection relative to a network box of the same score
    /// and visibility (about their precisions' ratio).
    pub refined_weight: f64,
    /// Scans that must detect a fruit before it is reported ([`FruitMap::confirmed`]).
    pub min_observations: u32,
    /// Base-frame box (minimum, maximum corner) a detection's centre must lie in to be mapped.
    pub crop_box: Option<([f64; 3], [f64; 3])>,
}

impl Default for MapParams {
    fn default() -> Self {
        crate::params::Params::default().map.to_map().expect("default map parameters are valid")
    }
}

/// A detection in `base_link`.
#[derive(Debug, Clone, PartialEq)]
pub struct BaseDetection {
    pub class: usize,
    pub center: Vector3<f64>,
    pub diameter: f64,
    /// Axis-aligned size in base_link (the camera-frame box rotated, then boxed again).
    pub size: Vector3<f64>,
    pub score: f64,
    pub occlusion: f64,
    /// Centre and diameter from the sphere fit (`refine.*`).
    pub refined: bool,
}

/// A camera-frame detection in `base_link`.
pub fn to_base(d: &Detection, t_base_camera: &Isometry3<f64>) -> BaseDetection {
    let c = t_base_camera * Point3::from(d.center);
    let r = t_base_camera.rotation.to_rotation_matrix().into_inner().abs();
    BaseDetection { class: d.class, center: c.coords, diameter: d.diameter, size: r * Vector3::from(d.size), score: d.score, occlusion: d.occlusion, refined: d.refined }
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MapFruit {
    pub id: u32,
    pub class: usize,
    pub center: [f64; 3],
    pub diameter: f64,
    pub size: [f64; 3],
    /// The best score any view gave it.
    pub score: f64,
    /// Predicted occlusion of the estimate kept (NMS) or of the latest view (fusion).
    pub occlusion: f64,
    /// Scans that detected it.
    pub observations: u32,
    /// Stamps of the latest scans that detected it (at most [`RECENT_STAMPS`]): when two
    /// entries of one fruit merge, a scan both were detected in counts once.
    #[serde(skip)]
    pub recent_stamps: Vec<u64>,
    /// Stamps (ns, the scans' header stamps exactly) of the first and latest scans that
    /// detected it.
    pub first_seen: u64,
    pub last_seen: u64,
    /// Fusion weight accumulated so far (Σ score × visibility).
    pub weight: f64,
    /// The detections' own estimate (fused or kept as `merge` says): what `center` and
    /// `diameter` are unless the sphere fit replaced them, and that fit's prior.
    pub detected_center: [f64; 3],
    pub detected_diameter: f64,
    /// `center` and `diameter` are the sphere fitted to the returns of every view that
    /// detected the fruit ([`FruitMap::refine`]).
    pub sphere_fit: bool,
    /// The latest sphere fit's best view's visible share, trusted or not (0 before any fit, or
    /// when too few returns to fit): how whole some view saw it, against `refine.min_visible`.
    pub best_visible: f64,
}

impl MapFruit {
    /// The cube of its diameter, which global NMS compares (fruits are near-spherical; the
    /// base-frame box of a rotated camera box would be inflated).
    pub fn cube(&self) -> Box3 {
        Box3::from_center_size(self.center, [self.diameter; 3])
    }

    /// The cube of the detections' own estimate: a new detection matches a fruit by this too,
    /// so a sphere fit that moved the fruit does not split it from its next detections.
    pub fn detected_cube(&self) -> Box3 {
        Box3::from_center_size(self.detected_center, [self.detected_diameter; 3])
    }
}

/// What one update did.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct MapUpdate {
    /// Per detection (in the order given), the map entry it joined or started; `None` when it
    /// was not mapped (non-finite, outside the crop box).
    #[serde(skip)]
    pub fruit_ids: Vec<Option<u32>>,
    pub matched: usize,
    pub added: usize,
    /// Detections with a non-finite centre, diameter or score, skipped.
    pub rejected: usize,
    /// Detections whose centre lies outside `crop_box`, not mapped.
    pub outside_crop_box: usize,
}

#[derive(Debug, Clone)]
pub struct FruitMap {
    pub params: MapParams,
    pub fruits: Vec<MapFruit>,
    next_id: u32,
    /// Per fruit id, the returns near it of the latest views that detected it (base_link).
    returns: HashMap<u32, Vec<ViewRays>>,
}

/// Views (sensor poses; the scans of one pose are merged) whose returns a fruit keeps for
/// its sphere fit; older ones are let go so a long-running node's memory stays bounded.
pub const SPHERE_FIT_VIEWS: usize = 8;

impl FruitMap {
    pub fn new(params: MapParams) -> Self {
        FruitMap { params, fruits: Vec::new(), next_id: 1, returns: HashMap::new() }
    }

    /// Forgets every fruit and candidate (a new tree, the platform moved on). Ids keep
    /// counting up, so an id never names two fruits. Returns how many entries went.
    pub fn clear(&mut self) -> usize {
        self.returns.clear();
        std::mem::take(&mut self.fruits).len()
    }

    /// Every fruit back to its detections' estimate: the sphere fits are no longer kept up to
    /// date (`refine.enabled` turned off while running), and a fit is held only until the next
    /// refit.
    /// Removes the fruits whose centre lies outside `crop_box` (a box set while the map ran:
    /// what it keeps out of the map from then on, it keeps out of what was mapped before);
    /// returns their ids.
    pub fn remove_outside_crop_box(&mut self) -> Vec<u32> {
        let Some((lo, hi)) = self.params.crop_box else { return Vec::new() };
        let outside = |f: &MapFruit| outside_box(&f.center, &lo, &hi);
        let removed: Vec<u32> = self.fruits.iter().filter(|f| outside(f)).map(|f| f.id).collect();
        self.fruits.retain(|f| !outside(f));
        for id in &removed {
            self.returns.remove(id);
        }
        removed
    }

    pub fn drop_sphere_fits(&mut self) {
        for f in &mut self.fruits {
            f.center = f.detected_center;
            f.diameter = f.detected_diameter;
            f.sphere_fit = false;
        }
    }

    /// Merges one view's detections (base_link). Detections are taken in score order; each
    /// matches the free map fruit of the same class it overlaps most (IoU above
    /// `merge_iou`), else starts a new fruit. A map fruit takes at most one detection per view,
    /// so two touching apples seen in one view stay two.
    pub fn update(&mut self, detections: &[BaseDetection], stamp: u64) -> MapUpdate {
        let mut out = MapUpdate { fruit_ids: vec![None; detections.len()], ..Default::default() };
        let mut order: Vec<usize> = (0..detections.len()).collect();
        order.sort_by(|a, b| detections[*b].score.total_cmp(&detections[*a].score));
        let mut taken = vec![false; self.fruits.len()];
        for i in order {
            let d = &detections[i];
            let finite = d.center.iter().chain(d.size.iter()).all(|v| v.is_finite()) && d.diameter.is_finite() && d.diameter > 0.0 && d.score.is_finite();
            if !finite {
                out.rejected += 1;
                continue;
            }
            if let Some((lo, hi)) = &self.params.crop_box {
                if outside_box(&[d.center.x, d.center.y, d.center.z], lo, hi) {
                    out.outside_crop_box += 1;
                    continue;
                }
            }
            let cube = Box3::from_center_size(d.center.into(), [d.diameter; 3]);
            let best = (0..taken.len())
                .filter(|j| !taken[*j] && self.fruits[*j].class == d.class)
                .map(|j| (j, iou(&cube, &self.fruits[j].cube()).max(iou(&cube, &self.fruits[j].detected_cube()))))
                .filter(|(_, v)| *v > self.params.merge_iou)
                .max_by(|a, b| a.1.total_cmp(&b.1));
            // Floored above zero: two detections scored 0 would otherwise fuse to 0/0.
            let w = (d.score.max(0.0) * (1.0 - d.occlusion.clamp(0.0, 1.0)).max(1e-3) * if d.refined { self.params.refined_weight } else { 1.0 }).max(f64::MIN_POSITIVE);
            match best {
                Some((j, _)) => {
                    taken[j] = true;
                    out.matched += 1;
                    out.fruit_ids[i] = Some(self.fruits[j].id);
                    let f = &mut self.fruits[j];
                    match self.params.merge {
                        MergeMode::Nms => {
                            if d.score > f.score {
                                f.detected_center = d.center.into();
                                f.detected_diameter = d.diameter;
                                f.size = d.size.into();
                                f.occlusion = d.occlusion;
                            }
                        }
                        MergeMode::Fusion => {
                            let total = f.weight + w;
                            let mix = |a: f64, b: f64| (a * f.weight + b * w) / total;
                            let c = f.detected_center;
                            f.detected_center = [mix(c[0], d.center.x), mix(c[1], d.center.y), mix(c[2], d.center.z)];
                            f.detected_diameter = mix(f.detected_diameter, d.diameter);
                            f.size = [mix(f.size[0], d.size.x), mix(f.size[1], d.size.y), mix(f.size[2], d.size.z)];
                            f.occlusion = d.occlusion;
                        }
                    }
                    // A sphere fit of earlier views holds until `refine` refits with this one.
                    if !f.sphere_fit {
                        f.center = f.detected_center;
                        f.diameter = f.detected_diameter;
                    }
                    f.score = f.score.max(d.score);
                    f.weight += w;
                    // Observations count scans: the same scan twice (a message delivered or
                    // recorded twice) is one, as `absorb` counts a scan two entries share once.
                    if !f.recent_stamps.contains(&stamp) {
                        f.observations += 1;
                    }
                    note_stamp(&mut f.recent_stamps, stamp);
                    f.last_seen = stamp;
                }
                None => {
                    out.added += 1;
                    out.fruit_ids[i] = Some(self.next_id);
                    self.fruits.push(MapFruit {
                        id: self.next_id,
                        class: d.class,
                        center: d.center.into(),
                        diameter: d.diameter,
                        size: d.size.into(),
                        score: d.score,
                        occlusion: d.occlusion,
                        observations: 1,
                        recent_stamps: vec![stamp],
                        first_seen: stamp,
                        last_seen: stamp,
                        weight: w,
                        detected_center: d.center.into(),
                        detected_diameter: d.diameter,
                        sphere_fit: false,
                        best_visible: 0.0,
                    });
                    self.next_id += 1;
                }
            }
        }
        out
    }

    /// Refits every fruit detected in the scan stamped `stamp` to the returns near it of all
    /// the views (up to [`SPHERE_FIT_VIEWS`]) that detected it: a view that saw a fruit whole
    /// fixes its size, and the partial views then pin its centre. `xyz`, `colour`: the scan's
    /// returns in base_link, colours from [`crate::infer::refine::return_colours`];
    /// `origin`: the Lidar's origin there. A fit that is not trusted leaves the detections'
    /// estimate.
    pub fn refine(&mut self, xyz: &[[f32; 3]], colour: &[ReturnColour], origin: [f64; 3], stamp: u64, params: &RefineParams) -> RefineStats {
        use rayon::prelude::*;
        let origin = Vector3::from(origin);
        let seen: Vec<usize> = (0..self.fruits.len()).filter(|i| self.fruits[*i].last_seen == stamp).collect();
        // Rays a little beyond the fit's reach, so a later prior that moved still has its own.
        let selections: Vec<ViewRays> = seen
            .par_iter()
            .map(|i| {
                let f = &self.fruits[*i];
                ViewRays::select(xyz, colour, origin, Vector3::from(f.detected_center), reach(f.detected_diameter) + 0.01, params.range_noise_m)
            })
            .collect();
        for (i, sel) in seen.iter().zip(selections) {
            let views = self.returns.entry(self.fruits[*i].id).or_default();
            match views.last_mut() {
                Some(last) if last.same_pose(&sel) => last.merge(sel),
                _ => views.push(sel),
            }
            if views.len() > SPHERE_FIT_VIEWS {
                views.remove(0);
            }
        }
        let fits: Vec<_> = seen
            .par_iter()
            .map(|i| {
                let f = &self.fruits[*i];
                let views = self.returns.get(&f.id).map(|v| v.as_slice()).unwrap_or_default();
                let prior = Vector3::from(f.detected_center);
                let origins: Vec<Vector3<f64>> = views.iter().map(|v| v.origin()).collect();
                // Candidates (detected in fewer than `min_observations` scans) are no fit's
                // neighbours: most are false or duplicate entries, and a neighbour takes the
                // rays it covers from the fit (a false one in front hides the fruit's own).
                let confirmed_others = self.confirmed().filter(|o| o.id != f.id).map(|o| (o.center, o.diameter));
                let neighbours = Neighbour::near(confirmed_others, usize::MAX, prior, reach(f.detected_diameter), &origins);
                fit_sphere_views(views, prior, f.detected_diameter, &neighbours, params)
            })
            .collect();
        let mut stats = RefineStats::default();
        for (i, fit) in seen.iter().zip(fits) {
            let f = &mut self.fruits[*i];
            f.best_visible = fit.as_ref().map_or(0.0, |fit| fit.best_visible());
            match fit.filter(|fit| fit.accepted(params)) {
                Some(fit) => {
                    f.center = fit.centre;
                    f.diameter = fit.diameter;
                    f.sphere_fit = true;
                    stats.refined += 1;
                }
                None => {
                    f.center = f.detected_center;
                    f.diameter = f.detected_diameter;
                    f.sphere_fit = false;
                    stats.kept += 1;
                }
            }
        }
        stats
    }

    /// Merges map fruits that overlap more than two real fruits can: same class, centres
    /// closer than [`DUPLICATE_OVERLAP`] × the sum of their radii. Such pairs come from two
    /// boxes one scan gave one fruit, or from a fit that moved a fruit onto another entry of
    /// it. The older entry takes the other's observations, returns and weight; their
    /// detections' estimates are fused by weight; a sphere fit of either holds until the next
    /// refit. The merged fruit keeps the older id, unless only the younger entry was reported
    /// (confirmed): then it keeps that one, so an id the node has published does not vanish
    /// into a candidate's. Returns the pairs (kept id, merged-away id).
    pub fn merge_overlapping(&mut self) -> Vec<(u32, u32)> {
        let mut merged = Vec::new();
        'again: loop {
            for i in 0..self.fruits.len() {
                for j in i + 1..self.fruits.len() {
                    let (a, b) = (&self.fruits[i], &self.fruits[j]);
                    let gap = (Vector3::from(a.center) - Vector3::from(b.center)).norm();
                    if a.class == b.class && gap < DUPLICATE_OVERLAP * (a.diameter + b.diameter) / 2.0 {
                        let other = self.fruits.remove(j);
                        let views = self.returns.remove(&other.id).unwrap_or_default();
                        let min = self.params.min_observations;
                        let keep = &mut self.fruits[i];
                        let old_id = keep.id;
                        let id = if other.observations >= min && keep.observations < min { other.id } else { old_id };
                        absorb(keep, &other, self.params.merge);
                        keep.id = id;
                        // A pose both saw is kept once (its rays would count twice).
                        let mut kept = self.returns.remove(&old_id).unwrap_or_default();
                        let fresh: Vec<ViewRays> = views.into_iter().filter(|v| !kept.iter().any(|k| k.same_pose(v))).collect();
                        kept.extend(fresh);
                        if kept.len() > SPHERE_FIT_VIEWS {
                            kept.drain(..kept.len() - SPHERE_FIT_VIEWS);
                        }
                        self.returns.insert(id, kept);
                        merged.push((id, if id == old_id { other.id } else { old_id }));
                        continue 'again;
                    }
                }
            }
            return merged;
        }
    }

    /// The fruits detected in at least `min_observations` scans: what the map reports. The
    /// others are candidates, kept (and planned for) until more scans confirm them.
    pub fn confirmed(&self) -> impl Iterator<Item = &MapFruit> {
        self.fruits.iter().filter(|f| f.observations >= self.params.min_observations)
    }

    /// The fruits not yet [`confirmed`](Self::confirmed): detected in fewer scans.
    pub fn candidates(&self) -> impl Iterator<Item = &MapFruit> {
        self.fruits.iter().filter(|f| f.observations < self.params.min_observations)
    }

    pub fn len(&self) -> usize {
        self.fruits.len()
    }

    pub fn is_empty(&self) -> bool {
        self.fruits.is_empty()
    }
}

/// Two map fruits whose centres are closer than this share of the sum of their radii are
/// one fruit: real fruits touch at most (distance = the sum), and even with a centimetre's
/// error each two touching apples stay well above half of it.
pub const DUPLICATE_OVERLAP: f64 = 0.5;

/// Scan stamps a map fruit remembers, to count a scan once when two entries merge (entries
/// of one fruit come from the same or nearby scans).
pub const RECENT_STAMPS: usize = 32;

fn note_stamp(stamps: &mut Vec<u64>, stamp: u64) {
    if !stamps.contains(&stamp) {
        stamps.push(stamp);
    }
    if stamps.len() > RECENT_STAMPS {
        stamps.remove(0);
    }
}

/// `keep` takes `other`'s evidence (`keep` is the older entry); their
/// detections' estimates combine as `merge` combines a fruit's detections.
fn absorb(keep: &mut MapFruit, other: &MapFruit, merge: MergeMode) {
    let total = keep.weight + other.weight;
    match merge {
        MergeMode::Nms if other.score > keep.score => {
            (keep.detected_center, keep.detected_diameter, keep.size) = (other.detected_center, other.detected_diameter, other.size);
        }
        MergeMode::Nms => {}
        MergeMode::Fusion => {
            let mix = |a: f64, b: f64| (a * keep.weight + b * other.weight) / total;
            let (c, o) = (keep.detected_center, other.detected_center);
            keep.detected_center = [mix(c[0], o[0]), mix(c[1], o[1]), mix(c[2], o[2])];
            keep.detected_diameter = mix(keep.detected_diameter, other.detected_diameter);
            keep.size = [mix(keep.size[0], other.size[0]), mix(keep.size[1], other.size[1]), mix(keep.size[2], other.size[2])];
        }
    }
    if !keep.sphere_fit && other.sphere_fit {
        (keep.center, keep.diameter, keep.sphere_fit, keep.best_visible) = (other.center, other.diameter, true, other.best_visible);
    } else if !keep.sphere_fit {
        keep.best_visible = keep.best_visible.max(other.best_visible);
        (keep.center, keep.diameter) = (keep.detected_center, keep.detected_diameter);
    }
    if other.last_seen > keep.last_seen {
        keep.occlusion = other.occlusion;
    }
    keep.score = keep.score.max(other.score);
    keep.weight = total;
    let shared = other.recent_stamps.iter().filter(|s| keep.recent_stamps.contains(s)).count() as u32;
    keep.observations = (keep.observations + other.observations).saturating_sub(shared).max(keep.observations.max(other.observations));
    let mut stamps = keep.recent_stamps.clone();
    stamps.extend(other.recent_stamps.iter().filter(|s| !keep.recent_stamps.contains(s)));
    stamps.sort_unstable();
    stamps.drain(..stamps.len().saturating_sub(RECENT_STAMPS));
    keep.recent_stamps = stamps;
    keep.first_seen = keep.first_seen.min(other.first_seen);
    keep.last_seen = keep.last_seen.max(other.last_seen);
}

/// Whether a point lies outside the box of corners `lo`, `hi` (the map's crop box).
fn outside_box(p: &[f64; 3], lo: &[f64; 3], hi: &[f64; 3]) -> bool {
    (0..3).any(|k| p[k] < lo[k] || p[k] > hi[k])
}

/// Whether a base-frame point lies within `margin` of any detected fruit's sphere: such points
/// belong to the fruit, the rest are obstacles.
pub fn near_fruit(p: &Vector3<f64>, fruits: &[BaseDetection], margin: f64) -> bool {
    fruits.iter().any(|f| (p - f.center).norm() <= f.diameter / 2.0 + margin)
}

/// Splits a scan's points (base frame) after the map took its detections: a point within
/// radius + `margin` of a map fruit counts for that fruit, one near any of the scan's own
/// detections is left out, and the rest are obstacle points.
pub fn split_scan_points(points: impl Iterator<Item = Vector3<f64>>, map: &FruitMap, detections: &[BaseDetection], margin: f64) -> (Vec<Vector3<f64>>, std::collections::HashMap<u32, u32>) {
    let mut obstacles = Vec::new();
    let mut counts = std::collections::HashMap::new();
    for p in points {
        match map.fruits.iter().find(|f| (p - Vector3::from(f.center)).norm() <= f.diameter / 2.0 + margin) {
            Some(f) => *counts.entry(f.id).or_insert(0u32) += 1,
            None if !near_fruit(&p, detections, margin) => obstacles.push(p),
            None => {}
        }
    }
    (obstacles, counts)
}
