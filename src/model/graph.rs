//! The layer graph: nodes in execution order, each naming its inputs (earlier node ids) and
//! its weights. Executors interpret it; weight names and shapes come from it alone.

use super::ModelConfig;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Kernel {
    /// Submanifold k3 (stride 1): output coordinates = input coordinates.
    Sub3,
    /// 1x1 at the same coordinates.
    One,
    /// Strided k3 s2, and the residual branch's k1 s2 (same output coordinates).
    Down3,
    Down1,
    /// Generative transposed k2 s2.
    Up2,
}

impl Kernel {
    pub fn volume(self) -> usize {
        match self {
            Kernel::Sub3 | Kernel::Down3 => 27,
            Kernel::One | Kernel::Down1 => 1,
            Kernel::Up2 => 8,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub enum Node {
    /// The voxelized input, stride 1, 3 channels (rgb).
    Input,
    /// Convolution with weight `{name}.weight` of shape [K, c_in, c_out] (no bias).
    Conv { x: usize, name: String, kernel: Kernel, c_in: usize, c_out: usize },
    /// Batch norm `{name}.{weight,bias,running_mean,running_var}` ([c]).
    BatchNorm { x: usize, name: String, c: usize },
    Relu { x: usize },
    Elu { x: usize },
    /// k2 s2 max pool.
    MaxPool { x: usize },
    /// Sum of two tensors on the same coordinates (residual).
    Add { a: usize, b: usize },
    /// Sum over the union of two coordinate sets (missing rows are 0).
    UnionAdd { a: usize, b: usize },
    /// Keeps at most `keep` voxels of `x` whose parent in the head output `by` (at a coarser
    /// or the same stride: there a voxel is its own parent) has the highest classification
    /// logit.
    Prune { x: usize, by: usize, keep: usize },
    /// The shared head (`head.*`) at one level: [cls (classes), centerness, 6 distances,
    /// occlusion] logits, distances scaled by `head.scale` [levels].
    Head { x: usize, level: usize },
}

impl Node {
    /// The earlier nodes this one reads (a prune also its head level's output).
    pub fn inputs(&self) -> Vec<usize> {
        match self {
            Node::Input => vec![],
            Node::Conv { x, .. } | Node::BatchNorm { x, .. } | Node::Relu { x } | Node::Elu { x } | Node::MaxPool { x } | Node::Head { x, .. } => vec![*x],
            Node::Add { a, b } | Node::UnionAdd { a, b } => vec![*a, *b],
            Node::Prune { x, by, .. } => vec![*x, *by],
        }
    }
}

#[derive(Debug, Clone)]
pub struct Graph {
    pub config: ModelConfig,
    pub nodes: Vec<Node>,
    /// Head node ids, finest level first.
    pub heads: Vec<usize>,
}

impl Graph {
    /// Every weight tensor: name and shape, in graph order.
    pub fn weights(&self) -> Vec<(String, Vec<usize>)> {
        let mut w = Vec::new();
        for n in &self.nodes {
            match n {
                Node::Conv { name, kernel, c_in, c_out, .. } => w.push((format!("{name}.weight"), vec![kernel.volume(), *c_in, *c_out])),
                Node::BatchNorm { name, c, .. } => {
                    for p in ["weight", "bias", "running_mean", "running_var"] {
                        w.push((format!("{name}.{p}"), vec![*c]));
                    }
                }
                _ => {}
            }
        }
        let (c, k) = (self.config.head_channels, self.config.classes.len());
        w.push(("head.cls.weight".into(), vec![c, k]));
        w.push(("head.cls.bias".into(), vec![k]));
        w.push(("head.ctr.weight".into(), vec![c, 1]));
        w.push(("head.reg.weight".into(), vec![c, 6]));
        w.push(("head.occ.weight".into(), vec![c, 1]));
        w.push(("head.occ.bias".into(), vec![1]));
        w.push(("head.scale".into(), vec![self.config.head_levels]));
        w
    }
}

struct Builder {
    nodes: Vec<Node>,
}

impl Builder {
    fn push(&mut self, n: Node) -> usize {
        self.nodes.push(n);
        self.nodes.len() - 1
    }
    fn conv_bn(&mut self, x: usize, name: &str, kernel: Kernel, c_in: usize, c_out: usize) -> usize {
        let x = self.push(Node::Conv { x, name: format!("{name}.conv"), kernel, c_in, c_out });
        self.push(Node::BatchNorm { x, name: format!("{name}.bn"), c: c_out })
    }
    /// ME BasicBlock: conv3-BN-ReLU-conv3-BN (+ identity) then ReLU.
    fn basic_block(&mut self, x: usize, name: &str, c: usize) -> usize {
        let y = self.linear_residual_block(x, name, c);
        self.push(Node::Relu { x: y })
    }
    /// conv3-BN-ReLU-conv3-BN (+ identity), without the closing ReLU: with the second BN's
    /// scale at 0 it is exactly the identity (the decoder's features can be negative).
    fn linear_residual_block(&mut self, x: usize, name: &str, c: usize) -> usize {
        let y = self.conv_bn(x, &format!("{name}.conv1"), Kernel::Sub3, c, c);
        let y = self.push(Node::Relu { x: y });
        let y = self.conv_bn(y, &format!("{name}.conv2"), Kernel::Sub3, c, c);
        self.push(Node::Add { a: y, b: x })
    }
}

/// Whether a weight is the closing BN scale of a decoder block (initialised to 0).
pub fn is_zero_init(name: &str) -> bool {
    name.starts_with("decoder.") && name.contains(".block") && name.ends_with(".conv2.bn.weight")
}

/// The FF3D graph of a config: MinkResNet encoder, GSDN-style generative decoder with
/// pruning, shared anchor-free head with the occlusion output on the finest levels.
pub fn build_graph(config: &ModelConfig) -> Result<Graph, String> {
    config.validate()?;
    let mut b = Builder { nodes: Vec::new() };
    let input = b.push(Node::Input);
    let c0 = config.stem_channels;
    let mut x = if config.stem_downsample {
        let s = b.conv_bn(input, "stem", Kernel::Down3, 3, c0);
        let s = b.push(Node::Relu { x: s });
        b.push(Node::MaxPool { x: s })
    } else {
        let s = b.conv_bn(input, "stem", Kernel::Sub3, 3, c0);
        b.push(Node::Relu { x: s })
    };
    // Encoder: each stage opens with a stride-2 BasicBlock whose shortcut is a k1 s2 conv.
    let mut c_prev = c0;
    let mut stage_out = Vec::new();
    for (i, (&c, &blocks)) in config.stage_channels.iter().zip(&config.stage_blocks).enumerate() {
        let name = format!("stages.{i}.block0");
        let y = b.conv_bn(x, &format!("{name}.conv1"), Kernel::Down3, c_prev, c);
        let y = b.push(Node::Relu { x: y });
        let y = b.conv_bn(y, &format!("{name}.conv2"), Kernel::Sub3, c, c);
        let shortcut = b.conv_bn(x, &format!("{name}.down"), Kernel::Down1, c_prev, c);
        let y = b.push(Node::Add { a: y, b: shortcut });
        x = b.push(Node::Relu { x: y });
        for j in 1..blocks {
            x = b.basic_block(x, &format!("stages.{i}.block{j}"), c);
        }
        stage_out.push(x);
        c_prev = c;
    }
    // Decoder, coarse to fine over stages decoder_from..; heads on the finest head_levels.
    let levels: Vec<usize> = (config.decoder_from..config.stage_channels.len()).collect();
    let mut heads = vec![0usize; config.head_levels];
    let mut up: Option<usize> = None;
    let mut coarser_head: Option<usize> = None;
    for (rank, &stage) in levels.iter().enumerate().rev() {
        let c = config.stage_channels[stage];
        let mut y = stage_out[stage];
        if let Some(u) = up {
            y = b.push(Node::UnionAdd { a: y, b: u });
            if let Some(h) = coarser_head {
                y = b.push(Node::Prune { x: y, by: h, keep: config.prune_keep });
            }
        }
        let name = format!("decoder.{rank}");
        if rank < config.head_levels {
            for j in 0..config.decoder_blocks {
                y = b.linear_residual_block(y, &format!("{name}.block{j}"), c);
            }
            let o = b.conv_bn(y, &format!("{name}.out"), Kernel::Sub3, c, config.head_channels);
            let o = b.push(Node::Elu { x: o });
            let h = b.push(Node::Head { x: o, level: rank });
            heads[rank] = h;
            coarser_head = Some(h);
        }
        if rank > 0 {
            let c_fine = config.stage_channels[levels[rank - 1]];
            let parents = match coarser_head {
                Some(h) if rank < config.head_levels && config.generate_keep > 0 => b.push(Node::Prune { x: y, by: h, keep: config.generate_keep }),
                _ => y,
            };
            let u = b.conv_bn(parents, &format!("{name}.up"), Kernel::Up2, c, c_fine);
            let u = b.push(Node::Elu { x: u });
            let u = b.conv_bn(u, &format!("{name}.up_conv"), Kernel::Sub3, c_fine, c_fine);
            up = Some(b.push(Node::Elu { x: u }));
        }
    }
    Ok(Graph { config: config.clone(), nodes: b.nodes, heads })
}
