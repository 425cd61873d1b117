use std::collections::HashMap;

use super::{transform_to_iso, Iso, PoseError};
use crate::msgs::TFMessage;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum TfError {
    #[error("no transform chain connects '{target}' and '{from}' (known frames: {known})")]
    NotConnected { target: String, from: String, known: String },
    #[error("transform {parent} -> {child}: {error}")]
    BadTransform { parent: String, child: String, error: PoseError },
    #[error("transform chain from '{0}' loops")]
    Loop(String),
    #[error("transform '{parent}' -> '{child}' refused: {why}")]
    Refused { parent: String, child: String, why: &'static str },
}

/// A tree of static transforms: each child frame has one parent and `T_parent_child`.
#[derive(Debug, Clone, Default)]
pub struct StaticTfTree {
    parent_of: HashMap<String, (String, Iso)>,
}

impl StaticTfTree {
    /// Adds every valid transform of a TFMessage and returns one error per invalid one (a
    /// bad transform does not keep the message's others out: robot_state_publisher sends
    /// all of a robot's static transforms in one message). A later transform of the same
    /// child replaces the earlier one (as tf2 does for static transforms).
    pub fn add_message(&mut self, msg: &TFMessage) -> Vec<TfError> {
        let mut errors = Vec::new();
        for t in &msg.transforms {
            let parent = frame_name(&t.header.frame_id).to_string();
            let child = frame_name(&t.child_frame_id).to_string();
            // Refused, as tf2 refuses the first two: each would break every lookup through
            // `child` (a frame its own parent, or a chain that never reaches a root).
            let why = if parent.is_empty() || child.is_empty() {
                Some("a frame name is empty")
            } else if parent == child {
                Some("a frame cannot be its own parent")
            } else if self.has_ancestor(&parent, &child) {
                Some("it would close a loop (the child is already above the parent)")
            } else {
                None
            };
            if let Some(why) = why {
                errors.push(TfError::Refused { parent, child, why });
                continue;
            }
            match transform_to_iso(&t.transform) {
                Ok(iso) => {
                    self.parent_of.insert(child, (parent, iso));
                }
                Err(error) => errors.push(TfError::BadTransform { parent, child, error }),
            }
        }
        errors
    }

    pub fn insert(&mut self, parent: &str, child: &str, t_parent_child: Iso) {
        self.parent_of.insert(child.to_string(), (parent.to_string(), t_parent_child));
    }

    /// Whether `ancestor` is on the chain from `frame` to its root (`frame` itself included).
    fn has_ancestor(&self, frame: &str, ancestor: &str) -> bool {
        let mut current = frame;
        for _ in 0..=self.parent_of.len() {
            if current == ancestor {
                return true;
            }
            match self.parent_of.get(current) {
                Some((parent, _)) => current = parent,
                None => return false,
            }
        }
        // A loop already there (only `insert` can make one): not through `ancestor`.
        false
    }

    pub fn is_empty(&self) -> bool {
        self.parent_of.is_empty()
    }

    /// `T_root_frame` and the root's name.
    fn to_root(&self, frame: &str) -> Result<(String, Iso), TfError> {
        let mut t = Iso::identity();
        let mut current = frame.to_string();
        for _ in 0..=self.parent_of.len() {
            match self.parent_of.get(&current) {
                Some((parent, t_parent_child)) => {
                    t = t_parent_child * t;
                    current = parent.clone();
                }
                None => return Ok((current, t)),
            }
        }
        Err(TfError::Loop(frame.to_string()))
    }

    /// `T_target_source`: maps coordinates in `source` to `target`.
    pub fn lookup(&self, target: &str, source: &str) -> Result<Iso, TfError> {
        let (root_t, t_root_target) = self.to_root(frame_name(target))?;
        let (root_s, t_root_source) = self.to_root(frame_name(source))?;
        if root_t != root_s {
            let mut known: Vec<&str> = self.parent_of.keys().map(String::as_str).collect();
            known.extend(self.parent_of.values().map(|(p, _)| p.as_str()));
            known.sort();
            known.dedup();
            return Err(TfError::NotConnected { target: target.into(), from: source.into(), known: known.join(", ") });
        }
        Ok(t_root_target.inverse() * t_root_source)
    }
}

/// A frame name as tf2 compares it: without a leading '/' (ROS 1's form).
pub fn frame_name(frame: &str) -> &str {
    frame.trim_start_matches('/')
}
