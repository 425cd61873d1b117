//! Architecture configs. `paper` is FCAF3D's MinkResNet-34 with FF3D's heads; `compact` is
//! sized to train on a 2-core CPU and to give 6–9 cm apples enough positive locations.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    pub name: String,
    /// Voxel edge (m).
    pub voxel_size: f32,
    /// Stem: a k3 conv to `stem_channels`, with stride 2 and a k2 max pool (tensor stride 4,
    /// FCAF3D) when `stem_downsample`, else stride 1 (submanifold).
    pub stem_channels: usize,
    pub stem_downsample: bool,
    /// Encoder stages (each starts with a stride-2 conv): channels and BasicBlocks.
    pub stage_channels: Vec<usize>,
    pub stage_blocks: Vec<usize>,
    /// The decoder runs over stages `decoder_from..` (finest first); heads sit on its first
    /// `head_levels` (finest) levels.
    pub decoder_from: usize,
    pub head_levels: usize,
    /// Channels of the decoder's output blocks and of the shared head.
    pub head_channels: usize,
    /// Residual blocks (conv3-BN-ReLU-conv3-BN plus identity, no closing ReLU) on each head
    /// level between the union-add and the head's conv: more mixing of the surface voxels'
    /// features into the generated interior voxels the fruit's best locations sit on. The
    /// second BN's scale starts at 0, so a block starts as the identity and can be added to a
    /// trained model (`train --init-from`). Files without the field have none.
    #[serde(default)]
    pub decoder_blocks: usize,
    /// Voxels kept at most per decoder level after pruning.
    pub prune_keep: usize,
    /// When non-zero, a head level generates the children of only this many of its voxels,
    /// those its own head scores highest (GSDN's prune-then-generate), instead of all of them:
    /// the finer level then convolves the children near fruit, not those of every leaf.
    /// Files without the field generate from every voxel.
    #[serde(default)]
    pub generate_keep: usize,
    /// When set, the model also takes the Lidar points inside the image that the camera could
    /// not see (hidden by parallax, see `sensor::colorize`), with this colour in place of one
    /// they do not have: an apple behind a leaf from the camera's side is still a sphere of
    /// returns. The training loader and every call site feed them the same way
    /// (`infer::detector_input`). Files without the field take coloured points only (the paper).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hidden_points_rgb: Option<[f32; 3]>,
    pub classes: Vec<String>,
}

const MAX_STAGES: usize = 8;
const MAX_CHANNELS: usize = 4096;
const MAX_BLOCKS: usize = 64;
const MAX_KEEP: usize = 10_000_000;

/// The colour `train --hidden-points` gives the hidden points: pure blue, far from the red of
/// fruit and the green of leaves, and absent from a canopy's Lidar returns (sky gives none).
pub const HIDDEN_POINT_RGB: [f32; 3] = [0.0, 0.0, 1.0];

impl ModelConfig {
    /// FCAF3D's encoder (64/128/256/512, blocks 3-4-6-3, stem stride 4) with heads on the two
    /// finest levels (8 and 16 cm at 1 cm voxels), as the paper.
    pub fn paper() -> Self {
        ModelConfig {
            name: "paper".into(),
            voxel_size: 0.01,
            stem_channels: 64,
            stem_downsample: true,
            stage_channels: vec![64, 128, 256, 512],
            stage_blocks: vec![3, 4, 6, 3],
            decoder_from: 0,
            head_levels: 2,
            head_channels: 128,
            decoder_blocks: 0,
            prune_keep: 100_000,
            generate_keep: 0,
            hidden_points_rgb: None,
            classes: vec!["apple".into()],
        }
    }

    /// Small enough to train on this machine's 2 cores. The stem keeps stride 1 and the
    /// stages sit at strides 2, 4, 8, 16; the decoder runs over strides 4, 8, 16 and the heads
    /// over 4 and 8 (4 and 8 cm). With FCAF3D's stride-4 stem the finest head would sit every
    /// 8 cm, so an apple of 6–9 cm would own one location or none; at 4 cm it owns several
    /// (and the generative decoder adds interior voxels), which is what the centerness-based
    /// assignment needs.
    pub fn compact() -> Self {
        ModelConfig {
            name: "compact".into(),
            voxel_size: 0.01,
            stem_channels: 16,
            stem_downsample: false,
            stage_channels: vec![24, 32, 48, 64],
            stage_blocks: vec![1, 1, 1, 1],
            decoder_from: 1,
            head_levels: 2,
            head_channels: 32,
            decoder_blocks: 0,
            prune_keep: 40_000,
            generate_keep: 0,
            hidden_points_rgb: None,
            classes: vec!["apple".into()],
        }
    }

    pub fn by_name(name: &str) -> Option<Self> {
        match name {
            "paper" => Some(Self::paper()),
            "compact" => Some(Self::compact()),
            _ => None,
        }
    }

    /// Tensor stride of encoder stage `i`.
    pub fn stage_stride(&self, i: usize) -> i32 {
        let base = if self.stem_downsample { 4 } else { 1 };
        base * (2 << i)
    }

    /// Tensor strides of the head levels, finest first.
    pub fn head_strides(&self) -> Vec<i32> {
        (self.decoder_from..self.decoder_from + self.head_levels).map(|i| self.stage_stride(i)).collect()
    }

    /// Half the spacing of the finest head's locations (m): the test-time grid shift.
    pub fn half_head_cell(&self) -> f64 {
        self.head_strides()[0] as f64 * self.voxel_size as f64 / 2.0
    }

    /// How far from the origin (m, on each axis) a point may lie for this model: voxelization
    /// keeps indices below [`crate::sparse::MAX_VOXEL_INDEX`], less one finest head stride,
    /// twice the test-time grid shift (about 5.2 km at 1 cm voxels).
    pub fn grid_reach_m(&self) -> f32 {
        (crate::sparse::MAX_VOXEL_INDEX - self.head_strides()[0] as f32) * self.voxel_size
    }

    pub fn validate(&self) -> Result<(), String> {
        let n = self.stage_channels.len();
        if n == 0 || self.stage_blocks.len() != n {
            return Err("stage_channels and stage_blocks must have the same, non-zero length".into());
        }
        // Bounds far above any model this code trains, so a corrupt or crafted file's config is
        // an error here rather than a wrapped sum, a huge allocation or a zero stride later.
        if n > MAX_STAGES {
            return Err(format!("{n} stages: at most {MAX_STAGES}"));
        }
        let fits = self.decoder_from.checked_add(self.head_levels).is_some_and(|end| end <= n);
        if self.decoder_from >= n || self.head_levels == 0 || !fits {
            return Err(format!("decoder_from {} and head_levels {} do not fit {n} stages", self.decoder_from, self.head_levels));
        }
        let channels = self.stage_channels.iter().chain([&self.stem_channels, &self.head_channels]);
        if let Some(c) = channels.into_iter().find(|&&c| c == 0 || c > MAX_CHANNELS) {
            return Err(format!("{c} channels: every stage, the stem and the head need 1 to {MAX_CHANNELS}"));
        }
        if let Some(b) = self.stage_blocks.iter().chain([&self.decoder_blocks]).find(|&&b| b > MAX_BLOCKS) {
            return Err(format!("{b} blocks: stage_blocks and decoder_blocks take at most {MAX_BLOCKS}"));
        }
        if self.prune_keep == 0 || self.prune_keep > MAX_KEEP || self.generate_keep > MAX_KEEP {
            return Err(format!("prune_keep {} and generate_keep {}: 1 to {MAX_KEEP} and 0 to {MAX_KEEP}", self.prune_keep, self.generate_keep));
        }
        if !(self.voxel_size > 0.0 && self.voxel_size <= 1.0) || self.classes.is_empty() {
            return Err(format!("voxel_size {} must lie in (0, 1] m and classes be non-empty", self.voxel_size));
        }
        // Labels name their class; two classes of one name, or one without a name, could not
        // be told apart there.
        if let Some(c) = self.classes.iter().enumerate().find(|(i, c)| c.trim().is_empty() || self.classes[..*i].contains(c)) {
            return Err(format!("classes {:?}: class {} is empty or named twice", self.classes, c.0));
        }
        if let Some(c) = self.hidden_points_rgb {
            if !c.iter().all(|v| (0.0..=1.0).contains(v)) {
                return Err(format!("hidden_points_rgb {c:?} must lie in 0..1"));
            }
        }
        Ok(())
    }
}
