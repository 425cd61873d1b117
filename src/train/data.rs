//! Training data in ff3d's dataset format (see the README): per scan `NAME.bin` (f32 x y z
//! r g b, camera optical frame), `NAME.json` (boxes) and, for models that take them,
//! `NAME.hidden.bin` (f32 x y z of the points the camera could not see), listed in `index.json`.

use std::path::{Path, PathBuf};

use rand::Rng;
use serde::Deserialize;

#[derive(Debug, Clone, PartialEq)]
pub struct GtBox {
    pub center: [f64; 3],
    pub size: [f64; 3],
    pub class: usize,
    pub occlusion: f64,
    /// Points of the scan on the fruit (`u32::MAX` when the labels do not say).
    pub num_points: u32,
}

#[derive(Debug, Clone)]
pub struct Scan {
    pub name: String,
    pub xyz: Vec<[f32; 3]>,
    pub rgb: Vec<[f32; 3]>,
    pub boxes: Vec<GtBox>,
    /// Points of the files left out: a NaN or infinite coordinate or colour, or beyond half the
    /// detector grid's reach ([`crate::model::config::ModelConfig::grid_reach_m`]; half, so that
    /// augmentation's scaling, rotation and shift keep them inside it).
    pub left_out: usize,
}

#[derive(Deserialize)]
struct IndexEntry {
    name: String,
}

#[derive(Deserialize)]
struct Index {
    scans: Vec<IndexEntry>,
    /// The colouriser settings the scans were coloured with (`ff3d dataset` writes them;
    /// converted real scans may not say).
    #[serde(default)]
    colorize: Option<serde_json::Value>,
}

#[derive(Deserialize)]
struct LabelBox {
    class: String,
    center: [f64; 3],
    size: [f64; 3],
    #[serde(default)]
    occlusion: f64,
    #[serde(default = "unknown_points")]
    num_points: u32,
    #[serde(default)]
    hidden_points: u32,
}

fn unknown_points() -> u32 {
    u32::MAX
}

#[derive(Deserialize)]
struct Labels {
    boxes: Vec<LabelBox>,
}

fn read_index(dir: &Path) -> Result<Index, String> {
    let p = dir.join("index.json");
    let text = std::fs::read_to_string(&p).map_err(|e| format!("{}: {e}", p.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", p.display()))
}

/// Scan names listed in `DIR/index.json`.
pub fn list_scans(dir: &Path) -> Result<Vec<String>, String> {
    Ok(read_index(dir)?.scans.into_iter().map(|s| s.name).collect())
}

/// The colouriser settings `DIR/index.json` records (see [`crate::params::ColorizeParamsYaml::record`]);
/// None when it does not say.
pub fn dataset_colorize(dir: &Path) -> Result<Option<serde_json::Value>, String> {
    Ok(read_index(dir)?.colorize)
}

fn scan_path(dir: &Path, name: &str, ext: &str) -> PathBuf {
    dir.join("scans").join(format!("{name}.{ext}"))
}

/// Loads one scan as `config`'s model takes it; boxes of classes not in its classes are an
/// error naming the class. With `hidden_points_rgb` (a model that takes the hidden points) the
/// scan's `NAME.hidden.bin` is appended in that colour, and a box's point count includes its
/// hidden points. Points the model cannot take are left out and counted (`Scan::left_out`).
pub fn load_scan(dir: &Path, name: &str, config: &crate::model::config::ModelConfig) -> Result<Scan, String> {
    let (classes, hidden_points_rgb) = (&config.classes, config.hidden_points_rgb);
    let reach = config.grid_reach_m() / 2.0;
    let usable = |p: &[f32; 3]| p.iter().all(|v| v.abs() < reach);
    let mut left_out = 0;
    let bin_path = scan_path(dir, name, "bin");
    let bin = std::fs::read(&bin_path).map_err(|e| format!("{}: {e}", bin_path.display()))?;
    if bin.len() % 24 != 0 {
        return Err(format!("{}: {} bytes is not a whole number of 24-byte points", bin_path.display(), bin.len()));
    }
    let f = |bin: &[u8], i: usize| f32::from_le_bytes([bin[i], bin[i + 1], bin[i + 2], bin[i + 3]]);
    let n = bin.len() / 24;
    let mut xyz = Vec::with_capacity(n);
    let mut rgb = Vec::with_capacity(n);
    for p in 0..n {
        let o = p * 24;
        let (a, b) = ([f(&bin, o), f(&bin, o + 4), f(&bin, o + 8)], [f(&bin, o + 12), f(&bin, o + 16), f(&bin, o + 20)]);
        if usable(&a) && b.iter().all(|v| v.is_finite()) {
            xyz.push(a);
            rgb.push(b.map(|v| v.clamp(0.0, 1.0)));
        } else {
            left_out += 1;
        }
    }
    if let Some(colour) = hidden_points_rgb {
        let path = scan_path(dir, name, "hidden.bin");
        let bin = std::fs::read(&path).map_err(|e| format!("{}: {e} (the model takes the points the camera could not see; datasets written by ff3d dataset have them)", path.display()))?;
        if bin.len() % 12 != 0 {
            return Err(format!("{}: {} bytes is not a whole number of 12-byte points", path.display(), bin.len()));
        }
        for o in (0..bin.len()).step_by(12) {
            let a = [f(&bin, o), f(&bin, o + 4), f(&bin, o + 8)];
            if usable(&a) {
                xyz.push(a);
                rgb.push(colour);
            } else {
                left_out += 1;
            }
        }
    }
    let json_path = scan_path(dir, name, "json");
    let text = std::fs::read_to_string(&json_path).map_err(|e| format!("{}: {e}", json_path.display()))?;
    let labels: Labels = serde_json::from_str(&text).map_err(|e| format!("{}: {e}", json_path.display()))?;
    let boxes = labels
        .boxes
        .into_iter()
        .map(|b| {
            let class = classes.iter().position(|c| *c == b.class).ok_or_else(|| format!("{}: unknown class '{}' (model classes: {classes:?})", json_path.display(), b.class))?;
            if !b.size.iter().all(|s| *s > 0.0 && s.is_finite()) || !b.center.iter().all(|c| c.is_finite()) {
                return Err(format!("{}: a box has a non-positive or non-finite size or centre", json_path.display()));
            }
            Ok(GtBox { center: b.center, size: b.size, class, occlusion: b.occlusion.clamp(0.0, 1.0), num_points: if hidden_points_rgb.is_some() { b.num_points.saturating_add(b.hidden_points) } else { b.num_points } })
        })
        .collect::<Result<_, String>>()?;
    Ok(Scan { name: name.to_string(), xyz, rgb, boxes, left_out })
}

/// Augmentation (paper / FCAF3D style): rotation about the camera's up axis (−y), scaling,
/// translation, colour jitter and point dropout.
#[derive(Debug, Clone)]
pub struct Augment {
    pub max_rotation_rad: f64,
    pub scale: [f64; 2],
    pub translation_m: f64,
    pub colour_jitter: f64,
    pub max_dropout: f64,
}

impl Default for Augment {
    fn default() -> Self {
        Augment { max_rotation_rad: 0.3, scale: [0.9, 1.1], translation_m: 0.1, colour_jitter: 0.05, max_dropout: 0.3 }
    }
}

pub fn augment(scan: &Scan, a: &Augment, rng: &mut impl Rng) -> Scan {
    let angle = rng.random_range(-a.max_rotation_rad..=a.max_rotation_rad);
    let scale = rng.random_range(a.scale[0]..=a.scale[1]);
    let t = [rng.random_range(-a.translation_m..=a.translation_m), rng.random_range(-a.translation_m..=a.translation_m), rng.random_range(-a.translation_m..=a.translation_m)];
    let (s, c) = angle.sin_cos();
    // Rotation about y (the optical frame's vertical): x' = c x + s z, z' = -s x + c z.
    let tf = |p: [f64; 3]| [scale * (c * p[0] + s * p[2]) + t[0], scale * p[1] + t[1], scale * (-s * p[0] + c * p[2]) + t[2]];
    let keep = 1.0 - rng.random_range(0.0..=a.max_dropout);
    let gain = [rng.random_range(1.0 - a.colour_jitter..=1.0 + a.colour_jitter), rng.random_range(1.0 - a.colour_jitter..=1.0 + a.colour_jitter), rng.random_range(1.0 - a.colour_jitter..=1.0 + a.colour_jitter)];
    let mut xyz = Vec::with_capacity(scan.xyz.len());
    let mut rgb = Vec::with_capacity(scan.xyz.len());
    for (p, col) in scan.xyz.iter().zip(&scan.rgb) {
        if rng.random::<f64>() > keep {
            continue;
        }
        let q = tf([p[0] as f64, p[1] as f64, p[2] as f64]);
        xyz.push([q[0] as f32, q[1] as f32, q[2] as f32]);
        rgb.push([(col[0] * gain[0] as f32).clamp(0.0, 1.0), (col[1] * gain[1] as f32).clamp(0.0, 1.0), (col[2] * gain[2] as f32).clamp(0.0, 1.0)]);
    }
    // Boxes of spheres stay cubes under a rotation about y: rotate the centre, scale the size.
    let boxes = scan.boxes.iter().map(|b| GtBox { center: tf(b.center), size: b.size.map(|v| v * scale), ..b.clone() }).collect();
    Scan { name: scan.name.clone(), xyz, rgb, boxes, left_out: scan.left_out }
}
