//! Sphere refinement of detections from their Lidar rays.
//!
//! The network's boxes scatter by about a centimetre. The Lidar measures each return's
//! direction exactly and its range with a known noise, and fruit are near-spherical, so a
//! sphere fitted to the rays through and around a detection pins the fruit down better. Each
//! ray near a detection is explained either by the sphere (its first hit, Gaussian range
//! noise) or by something else (a leaf in front of it, the background beside it, a
//! neighbouring fruit); a ray the sphere covers whose return lies well behind the sphere's
//! surface is evidence against the sphere there, because fruit are opaque. The centre and
//! diameter maximise this likelihood with the detection as a Gaussian prior, by Nelder–Mead
//! over (centre, radius): four unknowns and a cheap objective, where a general optimisation
//! crate would add more than it saves.

use super::Detection;
use nalgebra::{Vector3, Vector4};

#[derive(Debug, Clone, PartialEq)]
pub struct RefineParams {
    /// Lidar range noise, standard deviation (m).
    pub range_noise_m: f64,
    /// The detector's scatter, the prior's standard deviations: centre per axis, diameter (m).
    pub centre_prior_m: f64,
    pub diameter_prior_m: f64,
    /// Returns whose colour has R / (R + G) at least this may be the fruit's (red and
    /// yellow apples: 0.45 and more; green leaves: 0.35–0.40); 0 treats every colour alike
    /// (green varieties).
    pub min_red_ratio: f64,
    /// Returns whose colour has HSV saturation (max − min) / max below this are not the
    /// fruit's: bark, stems and soil are brown but dull (about 0.37), ripe apples vivid
    /// (yellow-green 0.46, red 0.7); 0 turns the test off.
    pub min_saturation: f64,
    /// The chance that a return the camera did not see (`Unknown` colour) on a ray the
    /// sphere covers is the fruit's rather than something in front of it. Many such returns
    /// beside a fruit are leaves the fruit itself hides from the camera, near its depth
    /// within the range noise, so an even chance lets a fit grow onto them.
    pub uncoloured_fruit_prior: f64,
    /// How far (in range-noise standard deviations) a return of another colour may lie behind
    /// the sphere's surface on a ray it covers and still count as in front of it: leaves
    /// pressed against a fruit sit within the range noise of its surface, and without a gap
    /// each one the sphere covers costs up to ln 2, so fits shrink off them. Scaled by the
    /// cosine of the incidence, so it vanishes at the rim (see [`covered_density`]).
    pub leaf_gap_sigmas: f64,
    /// [`fill_uncoloured`]'s neighbourhood: the angle (rad) between an uncoloured return's ray
    /// and the coloured ones that give it their colour; 0: uncoloured returns stay so.
    pub fill_radius_rad: f64,
    /// Fits whose visible fraction (supporting returns over covered rays) is below this in
    /// every view are not trusted: the sphere may have slid under an occluder.
    pub min_visible: f64,
    /// Fits whose diameter differs from the detections' by more than this (m) are not
    /// trusted: a sphere that shrank onto a patch of the fruit's surface is seen whole there
    /// and so passes `min_visible`.
    pub max_diameter_change_m: f64,
    /// Returns the fitted sphere must explain (within 2σ of its surface); with fewer the
    /// detection is kept as the network gave it.
    pub min_points: usize,
}

/// What refinement did to one scan's detections.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct RefineStats {
    pub refined: usize,
    /// Kept as detected: too few returns near it, or no view saw enough of the fitted sphere.
    pub kept: usize,
}

impl RefineStats {
    pub fn add(&mut self, other: &RefineStats) {
        self.refined += other.refined;
        self.kept += other.kept;
    }
}

/// What a return's colour says: it may be the fruit's, it cannot be, or the camera did not
/// see the point (outside the image, or hidden from the camera by parallax).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReturnColour {
    Fruit,
    Other,
    Unknown,
}

/// What each of a scan's `returns` Lidar returns' colour says (`colored`: the colouriser's
/// output for them; the uncoloured ones are `Unknown`), by `params.min_red_ratio` and
/// `params.min_saturation`. The fits take every return, not only the coloured ones: the
/// parallax test hides the returns with the largest range noise, so the coloured ones alone
/// lie in front of the surface on average.
pub fn return_colours(returns: usize, colored: &crate::sensor::colorize::ColoredPoints, params: &RefineParams) -> Vec<ReturnColour> {
    let mut colour = vec![ReturnColour::Unknown; returns];
    for (i, c) in colored.source_index.iter().zip(&colored.rgb) {
        if let Some(slot) = colour.get_mut(*i as usize) {
            *slot = if may_be_fruit(*c, params) { ReturnColour::Fruit } else { ReturnColour::Other };
        }
    }
    colour
}

/// The share of an uncoloured return's coloured neighbours that must agree on a colour for it
/// to take that colour ([`fill_uncoloured`]).
pub const FILL_MIN_AGREEMENT: f64 = 0.8;

/// Gives each uncoloured return the colour its neighbours agree on. Most returns the camera
/// did not see are hidden by the colouriser's own occlusion test: range noise pushed them
/// behind the nearest depth around their pixel, which is the same surface's. They lie among
/// coloured returns of that surface, so the coloured returns whose rays pass within
/// [`RefineParams::fill_radius_rad`] of theirs (and whose ranges are within five range-noise
/// deviations) say what they hit: where at least [`FILL_MIN_AGREEMENT`] of at least three
/// such neighbours share a colour, the return takes it. Returns hidden by a nearer surface in
/// earnest (parallax) lie among other uncoloured ones and stay `Unknown`. A radius of 0
/// leaves the colours as they are. `xyz`: the returns in any frame, `origin`: the Lidar's
/// origin in it.
pub fn fill_uncoloured(colour: &mut [ReturnColour], xyz: &[[f32; 3]], origin: [f64; 3], params: &RefineParams) {
    use rayon::prelude::*;
    let (radius_rad, max_range_gap_m, min_agreement) = (params.fill_radius_rad, 5.0 * params.range_noise_m, FILL_MIN_AGREEMENT);
    if !(radius_rad > 0.0) || colour.len() != xyz.len() {
        return;
    }
    let origin = Vector3::from(origin);
    let rays: Vec<(Vector3<f64>, f64)> = xyz
        .iter()
        .map(|p| {
            let v = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) - origin;
            let range = v.norm();
            (if range > 1e-9 { v / range } else { Vector3::zeros() }, range)
        })
        .collect();
    // Coloured returns by the cell of their direction (unit vector over the radius).
    let cell = |d: &Vector3<f64>| [(d.x / radius_rad).floor() as i64, (d.y / radius_rad).floor() as i64, (d.z / radius_rad).floor() as i64];
    // Sorted by cell, so each cell is one run of `coloured`; `cells` maps a cell to its run.
    let mut coloured: Vec<([i64; 3], u32)> = (0..colour.len()).filter(|&i| colour[i] != ReturnColour::Unknown && rays[i].1 > 1e-9).map(|i| (cell(&rays[i].0), i as u32)).collect();
    coloured.sort_unstable();
    let mut cells: rustc_hash::FxHashMap<[i64; 3], std::ops::Range<usize>> = Default::default();
    for (at, (key, _)) in coloured.iter().enumerate() {
        cells.entry(*key).or_insert(at..at).end = at + 1;
    }
    let chord2 = radius_rad * radius_rad;
    let filled: Vec<(usize, ReturnColour)> = colour
        .par_iter()
        .enumerate()
        .filter(|(i, c)| **c == ReturnColour::Unknown && rays[*i].1 > 1e-9)
        .filter_map(|(i, _)| {
            let (dir, range) = rays[i];
            let k = cell(&dir);
            // The coloured returns in this cell and the 26 around it, within the radius and range gap.
            let near = (0..27)
                .filter_map(|n| cells.get(&[k[0] + n / 9 - 1, k[1] + n / 3 % 3 - 1, k[2] + n % 3 - 1]))
                .flat_map(|run| &coloured[run.clone()])
                .map(|&(_, j)| j)
                .filter(|&j| (rays[j as usize].0 - dir).norm_squared() < chord2 && (rays[j as usize].1 - range).abs() < max_range_gap_m);
            let (mut fruit, mut total) = (0usize, 0usize);
            for j in near {
                total += 1;
                fruit += (colour[j as usize] == ReturnColour::Fruit) as usize;
            }
            let other = total - fruit;
            if total < 3 {
                None
            } else if fruit as f64 >= min_agreement * total as f64 {
                Some((i, ReturnColour::Fruit))
            } else if other as f64 >= min_agreement * total as f64 {
                Some((i, ReturnColour::Other))
            } else {
                None
            }
        })
        .collect();
    for (i, c) in filled {
        colour[i] = c;
    }
}

/// Whether an sRGB colour may be the fruit's: red enough against green (not a leaf) and
/// saturated enough (not bark, a stem or soil, whose browns also lean red).
pub fn may_be_fruit(rgb: [u8; 3], params: &RefineParams) -> bool {
    let [r, g, b] = rgb.map(f64::from);
    let (max, min) = (r.max(g).max(b), r.min(g).min(b));
    let saturation = if max > 0.0 { (max - min) / max } else { 0.0 };
    r >= params.min_red_ratio * (r + g) && saturation >= params.min_saturation
}

/// One Lidar return seen from the sensor origin: unit direction and measured range.
#[derive(Debug, Clone)]
struct Ray {
    dir: Vector3<f64>,
    range: f64,
    colour: ReturnColour,
}

/// Density (1/m) of a return from anything but the fruit: uniform over half a metre.
const OTHER_DENSITY: f64 = 2.0;
/// Density floor (1/m) of a return behind the surface of a sphere that covers its ray (mixed
/// pixels at edges, a fruit that is not quite a sphere), and of a fruit-coloured return far in
/// front of it (another fruit, a leaf the image coloured): the penalty stays finite.
const BEHIND_DENSITY: f64 = 0.02;

/// [`BEHIND_DENSITY`] weighted by the chance that a return `z` range-noise deviations from the
/// surface lies behind it: the floor of a return not coloured as fruit. In front of the
/// surface such a return is already explained ([`covered_density`]'s `in_front`); a floor there
/// too would make every leaf return in front of a sphere a little likelier covered than not,
/// and a sphere whose rim leaves hide would grow onto them.
fn behind_floor(z: f64) -> f64 {
    BEHIND_DENSITY * 0.5 * libm::erfc(-z / std::f64::consts::SQRT_2)
}
/// Width (m) of the soft silhouette edge, about the spacing of neighbouring returns' feet;
/// keeps the objective continuous as rays enter and leave the sphere.
const EDGE_SOFTNESS_M: f64 = 0.001;
/// Rays one view gives a fit at most (evenly thinned beyond): the range noise averages down
/// as 1/√n, so more add little precision and cost time.
const MAX_RAYS_PER_VIEW: usize = 800;
/// Rays one pose (several scans merged by [`ViewRays::merge`]) gives a fit at most.
const MAX_RAYS_PER_POSE: usize = 4 * MAX_RAYS_PER_VIEW;
/// How far (in edge widths) outside a sphere's soft edge a ray still touches its silhouette;
/// beyond, the cover is below e^-30 and [`silhouette`] says None.
const SILHOUETTE_TAIL_EDGES: f64 = 30.0;
/// Sensor origins this close (m) are one pose: an arm holding still, its joint noise.
const SAME_POSE_M: f64 = 0.002;
/// Rays farther than this from the detection's sphere (beyond its radius) are not looked at.
const RAY_MARGIN_M: f64 = 0.025;

/// Where a sphere (centre `q` relative to the sensor origin, radius `r`) meets a ray: how
/// much its soft silhouette covers the ray (0..1), the first hit (at and beyond the
/// silhouette, the tangent point) and the cosine of the incidence there (0 at and beyond the
/// rim); None well outside the silhouette. The soft edge's middle
/// lies `model.edge_shift` outside the radius (negative: inside), see [`edge_shift`].
fn silhouette(q: &Vector3<f64>, r: f64, ray: &Ray, model: ReturnModel) -> Option<(f64, f64, f64)> {
    let along = ray.dir.dot(q);
    let perp2 = (q.norm_squared() - along * along).max(0.0);
    let edge = (perp2.sqrt() - r - model.edge_shift) / EDGE_SOFTNESS_M;
    if edge > SILHOUETTE_TAIL_EDGES {
        return None;
    }
    let depth = (r * r - perp2).max(0.0).sqrt();
    Some((1.0 / (1.0 + edge.exp()), along - depth, depth / r))
}

/// Where the soft edge's middle must sit relative to the sphere's radius (m) for the fit to
/// find a sphere's true radius, given the range noise `sigma`. Blending the densities across
/// the edge is not symmetric: covering a return from far behind costs ln(2 / 0.02) = 4.6,
/// leaving a fruit return uncovered at most ln(20 / 2) = 2.3 and less on average (its range
/// noise lowers its density), so with the edge's middle on the radius a fit comes out
/// smaller by about a fifth of the edge's width each side (0.5 mm in diameter on synthetic
/// scans, whatever the number of rays). The shift is where the expected log-likelihood of a
/// straight edge (fruit returns with Gaussian range noise on one side, returns far behind
/// on the other, evenly spread) peaks; it scales with [`EDGE_SOFTNESS_M`] and is computed
/// once per `sigma` (−0.22 mm for 2 cm).
pub fn edge_shift(sigma: f64) -> f64 {
    static SHIFTS: std::sync::Mutex<Vec<(u64, f64)>> = std::sync::Mutex::new(Vec::new());
    let key = sigma.to_bits();
    let mut shifts = SHIFTS.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    if let Some((_, shift)) = shifts.iter().find(|(k, _)| *k == key) {
        return *shift;
    }
    let shift = straight_edge_optimum(sigma) * EDGE_SOFTNESS_M;
    shifts.push((key, shift));
    shift
}

/// The soft edge's middle (in edge widths, from the true edge; negative: on the fruit's
/// side) that maximises the expected log-likelihood of [`edge_shift`]'s straight edge.
fn straight_edge_optimum(sigma: f64) -> f64 {
    let peak = 1.0 / (sigma * (2.0 * std::f64::consts::PI).sqrt());
    // Range noise from −4σ to 4σ: each step's normal density, which weighs it and is also the
    // fruit return's density there (over `peak`).
    let noise: Vec<f64> = (0..=40).map(|i| -4.0 + 0.2 * i as f64).map(|z| (-0.5 * z * z).exp()).collect();
    let total: f64 = noise.iter().sum();
    let log_likelihood = |middle: f64| -> f64 {
        (0..480)
            .map(|i| -12.0 + 0.05 * (i as f64 + 0.5))
            .map(|u| {
                let cover = 1.0 / (1.0 + (u - middle).exp());
                if u < 0.0 {
                    noise.iter().map(|w| w * (cover * (peak * w + BEHIND_DENSITY) + (1.0 - cover) * OTHER_DENSITY).ln()).sum::<f64>() / total
                } else {
                    (cover * BEHIND_DENSITY + (1.0 - cover) * OTHER_DENSITY).ln()
                }
            })
            .sum()
    };
    // Golden-section search: the log-likelihood is unimodal in the edge's position.
    let (mut lo, mut hi) = (-3.0, 1.0);
    let g = (5f64.sqrt() - 1.0) / 2.0;
    while hi - lo > 1e-4 {
        let (a, b) = (hi - g * (hi - lo), lo + g * (hi - lo));
        if log_likelihood(a) > log_likelihood(b) {
            hi = b;
        } else {
            lo = a;
        }
    }
    (lo + hi) / 2.0
}

/// What a return says about the surface it came from: the range noise (standard deviation,
/// m) and [`RefineParams::uncoloured_fruit_prior`].
#[derive(Debug, Clone, Copy)]
struct ReturnModel {
    sigma: f64,
    uncoloured_fruit: f64,
    /// [`RefineParams::leaf_gap_sigmas`].
    leaf_gap: f64,
    /// [`edge_shift`] for `sigma`.
    edge_shift: f64,
}

/// Density (1/m) of a ray's return given a sphere that covers the ray, first hit at `t` with
/// the incidence's cosine `cos_incidence`.
fn covered_density(ray: &Ray, t: f64, cos_incidence: f64, model: ReturnModel) -> f64 {
    let (sigma, uncoloured_fruit) = (model.sigma, model.uncoloured_fruit);
    let z = (ray.range - t) / sigma;
    // A fruit-coloured return on a covered ray is the fruit's (range noise both ways); any
    // other colour is something in front of it; an unseen colour, either, by the prior.
    let fruit = || (-0.5 * z * z).exp() / (sigma * (2.0 * std::f64::consts::PI).sqrt());
    let in_front = || {
        // The leaf gap is for leaves lying on the face; towards the rim it shrinks with the
        // incidence's cosine: there the surface lies about as deep as the centre, and a return
        // a little behind it is as likely from a leaf beside or behind the fruit, which the
        // sphere must not grow onto, as from one lying on it.
        let zf = z - model.leaf_gap * cos_incidence;
        if zf < -6.0 { OTHER_DENSITY } else { OTHER_DENSITY * 0.5 * libm::erfc(zf / std::f64::consts::SQRT_2) }
    };
    // The floors: see [`BEHIND_DENSITY`] and [`behind_floor`].
    let as_fruit = || fruit() + BEHIND_DENSITY;
    let as_other = || in_front() + behind_floor(z);
    match ray.colour {
        ReturnColour::Fruit => as_fruit(),
        ReturnColour::Other => as_other(),
        ReturnColour::Unknown => uncoloured_fruit * as_fruit() + (1.0 - uncoloured_fruit) * as_other(),
    }
}

/// How a ray's return is explained where the fitted sphere does not: by the neighbouring
/// fruit that covers the ray (its density; `hit`, where it is first hit when it covers the
/// ray), or by the background.
#[derive(Debug, Clone, Copy)]
struct Elsewhere {
    density: f64,
    hit: f64,
}

const BACKGROUND: Elsewhere = Elsewhere { density: OTHER_DENSITY, hit: f64::INFINITY };

impl Elsewhere {
    /// The explanation of `ray` (from `origin`) by the first of `neighbours` it meets.
    fn of(ray: &Ray, origin: &Vector3<f64>, neighbours: &[Neighbour], model: ReturnModel) -> Elsewhere {
        let mut best = BACKGROUND;
        for n in neighbours {
            if let Some((cover, t, cos)) = silhouette(&(n.centre - origin), n.radius, ray, model) {
                let candidate = Elsewhere { density: cover * covered_density(ray, t, cos, model) + (1.0 - cover) * OTHER_DENSITY, hit: if cover > 0.5 { t } else { f64::INFINITY } };
                if candidate.hit < best.hit || (best.hit.is_infinite() && candidate.density > best.density) {
                    best = candidate;
                }
            }
        }
        best
    }
}

/// Negative log-likelihood of one return given the sphere (centre `q` relative to the
/// sensor origin, radius `r`) and what explains it elsewhere. A neighbour in front of the
/// sphere on the ray hides the sphere there.
fn ray_nll(q: &Vector3<f64>, r: f64, ray: &Ray, model: ReturnModel, elsewhere: &Elsewhere) -> f64 {
    match silhouette(q, r, ray, model) {
        Some((cover, t, cos)) if elsewhere.hit >= t => -(cover * covered_density(ray, t, cos, model) + (1.0 - cover) * elsewhere.density).ln(),
        _ => -elsewhere.density.ln(),
    }
}

/// A sphere fitted to the rays of one or more views.
#[derive(Debug, Clone, PartialEq)]
pub struct SphereFit {
    pub centre: [f64; 3],
    pub diameter: f64,
    /// Returns on the fitted sphere's surface (not `Other`-coloured, within 2σ), all views.
    pub support: usize,
    /// Per view, the share of the rays the fitted sphere covers that see it (supporting
    /// returns over covered rays); the rest show something in front of it.
    pub visible: Vec<f64>,
    /// The detections' diameter the fit started from (its prior).
    pub prior_diameter: f64,
}

impl SphereFit {
    /// The best view's visible share: how well some view saw the fitted sphere whole.
    pub fn best_visible(&self) -> f64 {
        self.visible.iter().copied().fold(0.0, f64::max)
    }

    /// Whether the fit is trusted under `params` (enough returns, some view saw it whole, its
    /// size near the detections').
    pub fn accepted(&self, params: &RefineParams) -> bool {
        self.support >= params.min_points && self.best_visible() >= params.min_visible && (self.diameter - self.prior_diameter).abs() <= params.max_diameter_change_m
    }
}

/// One view's returns near a fruit: the sensor origin and the rays from it, in one frame.
#[derive(Debug, Clone)]
pub struct ViewRays {
    origin: Vector3<f64>,
    rays: Vec<Ray>,
}

impl ViewRays {
    /// The returns whose rays pass within `reach` of `centre` (the sphere the fit may use),
    /// less the `Other`-coloured ones far in front of it: those are explained alike by every
    /// sphere within reach (`sigma`: the range noise).
    pub fn select(xyz: &[[f32; 3]], colour: &[ReturnColour], origin: Vector3<f64>, centre: Vector3<f64>, reach: f64, sigma: f64) -> ViewRays {
        let q0 = centre - origin;
        let nearest_surface = q0.norm() - reach - 4.0 * sigma;
        let rays: Vec<Ray> = xyz
            .iter()
            .zip(colour)
            .filter_map(|(p, c)| {
                let v = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) - origin;
                let range = v.norm();
                if !(range > 1e-6) {
                    return None;
                }
                let dir = v / range;
                let along = dir.dot(&q0);
                let in_front = *c == ReturnColour::Other && range < nearest_surface;
                (along > 0.0 && !in_front && q0.norm_squared() - along * along < reach * reach).then_some(Ray { dir, range, colour: *c })
            })
            .collect();
        let step = rays.len().div_ceil(MAX_RAYS_PER_VIEW).max(1);
        ViewRays { origin, rays: rays.into_iter().step_by(step).collect() }
    }

    /// Whether `other` was taken from the same sensor pose (the arm held still between the
    /// scans), so the two are one view of the fruit.
    pub fn same_pose(&self, other: &ViewRays) -> bool {
        (self.origin - other.origin).norm() <= SAME_POSE_M
    }

    /// Adds the rays of another scan from (about) the same pose: each scan of the rosette
    /// covers a different part of the fruit's disc, so together they show whether the fitted
    /// sphere is seen whole. The new returns are re-expressed from this view's origin (their
    /// points exactly); beyond [`MAX_RAYS_PER_POSE`] the union is thinned evenly.
    pub fn merge(&mut self, other: ViewRays) {
        let shift = other.origin - self.origin;
        self.rays.extend(other.rays.into_iter().filter_map(|ray| {
            let v = shift + ray.dir * ray.range;
            let range = v.norm();
            (range > 1e-6).then(|| Ray { dir: v / range, range, colour: ray.colour })
        }));
        let step = self.rays.len().div_ceil(MAX_RAYS_PER_POSE).max(1);
        if step > 1 {
            self.rays = std::mem::take(&mut self.rays).into_iter().step_by(step).collect();
        }
    }

    /// The sensor origin the rays start from.
    pub fn origin(&self) -> Vector3<f64> {
        self.origin
    }

    pub fn len(&self) -> usize {
        self.rays.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rays.is_empty()
    }
}

/// Another fruit near the one fitted, as currently estimated: the rays it covers are its to
/// explain, so a fit neither grows onto a neighbour's returns nor counts a ray the
/// neighbour hides it on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    pub centre: Vector3<f64>,
    pub radius: f64,
}

impl Neighbour {
    /// The fruits (centre, diameter), bar the one at `index` itself, that may explain a ray the
    /// fit about `centre` looks at (the rays passing within `reach` of it) from one of the
    /// sensor `origins`: those whose spheres reach within `reach` of `centre`, and those whose
    /// silhouettes, as a sensor sees them, overlap the cone of those rays. A fruit in front of
    /// another and off to one side hides part of it without coming near it: its returns on the
    /// rays through the hidden part are fruit-coloured and lie far in front of the fitted
    /// sphere, and a fit that must explain them as its own shrinks onto the rest.
    pub fn near(fruits: impl IntoIterator<Item = ([f64; 3], f64)>, index: usize, centre: Vector3<f64>, reach: f64, origins: &[Vector3<f64>]) -> Vec<Neighbour> {
        fruits
            .into_iter()
            .enumerate()
            .filter(|(j, _)| *j != index)
            .map(|(_, (c, d))| Neighbour { centre: Vector3::from(c), radius: d / 2.0 })
            .filter(|n| n.radius > 0.0 && n.centre.iter().all(|v| v.is_finite()))
            .filter(|n| (n.centre - centre).norm() < reach + n.radius || origins.iter().any(|o| n.overlaps_cone(o, centre, reach)))
            .collect()
    }

    /// Whether, seen from `origin`, this fruit's silhouette with its soft edge's tail (where
    /// [`silhouette`] still answers) overlaps the cone of rays passing within `reach` of `centre`.
    fn overlaps_cone(&self, origin: &Vector3<f64>, centre: Vector3<f64>, reach: f64) -> bool {
        let (to_centre, to_fruit) = (centre - origin, self.centre - origin);
        let (d_centre, d_fruit, radius) = (to_centre.norm(), to_fruit.norm(), self.radius + SILHOUETTE_TAIL_EDGES * EDGE_SOFTNESS_M);
        if d_centre <= reach || d_fruit <= radius {
            return true;
        }
        to_centre.angle(&to_fruit) < (reach / d_centre).asin() + (radius / d_fruit).asin()
    }
}

/// The sphere fit when it is trusted (enough returns, some view saw it whole enough).
pub fn refine_views(views: &[ViewRays], prior_centre: Vector3<f64>, prior_diameter: f64, neighbours: &[Neighbour], params: &RefineParams) -> Option<SphereFit> {
    fit_sphere_views(views, prior_centre, prior_diameter, neighbours, params).filter(|f| f.accepted(params))
}

/// How far beyond the prior's radius a fit may use rays (and so reach): the rays looked at.
pub fn reach(prior_diameter: f64) -> f64 {
    prior_diameter / 2.0 + RAY_MARGIN_M
}

/// Refines each detection's centre and diameter in place (`xyz`, `colour`: the scan's returns
/// in the detections' frame, colours from [`return_colours`]; `sensor_origin`: the Lidar's origin in
/// that frame). The box becomes the cube of the new diameter; score, class and occlusion stay.
/// The scan's other detections are each fit's neighbours.
pub fn refine_detections(detections: &mut [Detection], xyz: &[[f32; 3]], colour: &[ReturnColour], sensor_origin: [f64; 3], params: &RefineParams) -> RefineStats {
    use rayon::prelude::*;
    let fits: Vec<Option<SphereFit>> = detections
        .par_iter()
        .enumerate()
        .map(|(i, d)| {
            let centre = Vector3::from(d.center);
            let reach = reach(d.diameter);
            let view = ViewRays::select(xyz, colour, Vector3::from(sensor_origin), centre, reach, params.range_noise_m);
            let neighbours = Neighbour::near(detections.iter().map(|o| (o.center, o.diameter)), i, centre, reach, &[Vector3::from(sensor_origin)]);
            refine_views(&[view], centre, d.diameter, &neighbours, params)
        })
        .collect();
    let mut stats = RefineStats::default();
    for (d, fit) in detections.iter_mut().zip(fits) {
        match fit {
            Some(f) => {
                d.center = f.centre;
                d.diameter = f.diameter;
                d.size = [f.diameter; 3];
                d.refined = true;
                stats.refined += 1;
            }
            None => stats.kept += 1,
        }
    }
    stats
}

/// The sphere that best explains one scan's rays through and around a detection.
pub fn fit_sphere(d: &Detection, xyz: &[[f32; 3]], colour: &[ReturnColour], sensor_origin: [f64; 3], params: &RefineParams) -> Option<SphereFit> {
    let centre = Vector3::from(d.center);
    let view = ViewRays::select(xyz, colour, Vector3::from(sensor_origin), centre, reach(d.diameter), params.range_noise_m);
    fit_sphere_views(&[view], centre, d.diameter, &[], params)
}

/// The sphere that best explains the rays of every view given, with the prior (centre,
/// diameter) from the detections; None when fewer than `min_points` rays were given or the
/// prior is degenerate. The rays should come from [`ViewRays::select`] about the same prior;
/// the rays `neighbours` cover are theirs to explain.
pub fn fit_sphere_views(views: &[ViewRays], prior_centre: Vector3<f64>, prior_diameter: f64, neighbours: &[Neighbour], params: &RefineParams) -> Option<SphereFit> {
    let total: usize = views.iter().map(|v| v.rays.len()).sum();
    if total < params.min_points || !(prior_diameter > 0.0) || !prior_centre.iter().all(|v| v.is_finite()) {
        return None;
    }
    let reach = reach(prior_diameter);
    let sigma = params.range_noise_m;
    let model = ReturnModel { sigma, uncoloured_fruit: params.uncoloured_fruit_prior, leaf_gap: params.leaf_gap_sigmas, edge_shift: edge_shift(sigma) };
    // What explains each ray where the sphere does not: fixed during the fit.
    let elsewhere: Vec<Vec<Elsewhere>> = views.iter().map(|v| v.rays.iter().map(|ray| Elsewhere::of(ray, &v.origin, neighbours, model)).collect()).collect();
    let objective = |x: &Vector4<f64>| -> f64 {
        let c = Vector3::new(x[0], x[1], x[2]);
        let r = x[3];
        // The sphere stays inside the rays looked at, so every ray it covers is counted.
        if !(r > 0.005) || (c - prior_centre).norm() + r > reach - 3.0 * EDGE_SOFTNESS_M {
            return f64::INFINITY;
        }
        let data: f64 = views
            .iter()
            .zip(&elsewhere)
            .map(|(v, e)| {
                let q = c - v.origin;
                v.rays.iter().zip(e).map(|(ray, e)| ray_nll(&q, r, ray, model, e)).sum::<f64>()
            })
            .sum();
        let prior = (c - prior_centre).norm_squared() / (2.0 * params.centre_prior_m.powi(2)) + (2.0 * r - prior_diameter).powi(2) / (2.0 * params.diameter_prior_m.powi(2));
        data + prior
    };
    let start = Vector4::new(prior_centre.x, prior_centre.y, prior_centre.z, prior_diameter / 2.0);
    let steps = Vector4::new(0.005, 0.005, 0.005, 0.003);
    // A restart from the first optimum escapes a collapsed simplex.
    let first = nelder_mead(&objective, start, steps, FIT_MAX_EVALS, FIT_TOL_M);
    let best = nelder_mead(&objective, first, steps * 0.5, FIT_MAX_EVALS, FIT_TOL_M);
    if !best.iter().all(|v| v.is_finite()) {
        return None;
    }
    let (c, r) = (Vector3::new(best[0], best[1], best[2]), best[3]);
    let mut support = 0;
    let mut visible = Vec::with_capacity(views.len());
    for v in views {
        let q = c - v.origin;
        let (mut covered, mut seen) = (0usize, 0usize);
        for ray in &v.rays {
            let along = ray.dir.dot(&q);
            let perp2 = q.norm_squared() - along * along;
            if perp2 < r * r {
                covered += 1;
                if ray.colour != ReturnColour::Other && (ray.range - (along - (r * r - perp2).sqrt())).abs() < 2.0 * sigma {
                    seen += 1;
                }
            }
        }
        support += seen;
        visible.push(if covered == 0 { 0.0 } else { seen as f64 / covered as f64 });
    }
    Some(SphereFit { centre: [c.x, c.y, c.z], diameter: 2.0 * r, support, visible, prior_diameter })
}

/// The fit stops when its simplex has shrunk to this size (m): well below the range noise's
/// reach, so the result follows its start continuously. Stopping on a spread of objective
/// values instead left fits tens of micrometres apart from starts a micrometre apart, and
/// the CPU and GPU executors' refined detections 0.4 mm apart.
const FIT_TOL_M: f64 = 1e-6;
/// Objective evaluations one Nelder–Mead run takes at most.
const FIT_MAX_EVALS: usize = 1000;

/// Nelder–Mead minimisation from `start` with an axis simplex of `steps`; stops after
/// `max_evals` evaluations or when every vertex lies within `tol` (each coordinate) of the best.
fn nelder_mead(f: &impl Fn(&Vector4<f64>) -> f64, start: Vector4<f64>, steps: Vector4<f64>, max_evals: usize, tol: f64) -> Vector4<f64> {
    let mut simplex: Vec<(Vector4<f64>, f64)> = vec![(start, f(&start))];
    for i in 0..4 {
        let mut x = start;
        x[i] += steps[i];
        simplex.push((x, f(&x)));
    }
    let mut evals = 5;
    while evals < max_evals {
        simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
        let best = simplex[0].0;
        if simplex[1..].iter().all(|v| (v.0 - best).amax() < tol) {
            break;
        }
        let centroid = simplex[..4].iter().map(|s| s.0).sum::<Vector4<f64>>() / 4.0;
        let worst = simplex[4];
        let at = |k: f64| centroid + (worst.0 - centroid) * k;
        let reflected = at(-1.0);
        let fr = f(&reflected);
        evals += 1;
        if fr < simplex[0].1 {
            let expanded = at(-2.0);
            let fe = f(&expanded);
            evals += 1;
            simplex[4] = if fe < fr { (expanded, fe) } else { (reflected, fr) };
        } else if fr < simplex[3].1 {
            simplex[4] = (reflected, fr);
        } else {
            let contracted = if fr < worst.1 { at(-0.5) } else { at(0.5) };
            let fc = f(&contracted);
            evals += 1;
            if fc < worst.1.min(fr) {
                simplex[4] = (contracted, fc);
            } else {
                for s in simplex.iter_mut().skip(1) {
                    s.0 = best + (s.0 - best) * 0.5;
                    s.1 = f(&s.0);
                }
                evals += 4;
            }
        }
    }
    simplex.iter().min_by(|a, b| a.1.total_cmp(&b.1)).map(|s| s.0).unwrap_or(start)
}
