//! Approximate-time matching of a Lidar cloud with the camera image and pose nearest to its
//! stamp (within `slop`). A cloud is matched as soon as it can be matched for certain: once
//! an image (and pose) stamped at or after it has arrived, no later message can be nearer.
//! Topics arrive in no fixed order over DDS, so a cloud waits for its pose even when a pose is
//! optional (`require_pose` false): until a pose stamped at or after it arrives, or the next
//! cloud does (the pose lags or is lost; the cloud goes on without one, counted). Once
//! `CAMERA_ONLY_AFTER` clouds went without a pose and none has ever come (a camera-only
//! setup), clouds no longer wait.

use std::collections::VecDeque;

/// Clouds matched without any pose having arrived after which a pose is no longer waited for.
pub const CAMERA_ONLY_AFTER: u64 = 3;

/// Poses kept waiting for clouds at least (2 s of a 500 Hz stream).
pub const MIN_POSES_KEPT: usize = 1024;

/// An image, pose or cloud stamped further than this after a cloud does not tell it that
/// nothing nearer will come: one bad stamp (a clock glitch, `sec = i32::MAX`) would
/// otherwise stay the newest for ever and release every later cloud before its own image
/// (or, a cloud's, before its own pose).
pub const FUTURE_HORIZON_NS: u64 = 10_000_000_000;

#[derive(Debug, Clone, PartialEq)]
pub struct Stamped<T> {
    pub stamp_ns: u64,
    pub value: T,
}

/// One synchronized set.
#[derive(Debug, Clone, PartialEq)]
pub struct Matched<C, I, P> {
    pub cloud: Stamped<C>,
    pub image: Stamped<I>,
    pub pose: Option<Stamped<P>>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DropReason {
    NoImageWithinSlop,
    NoPoseWithinSlop,
    /// More clouds waited than `max_pending`; the oldest went.
    QueueFull,
    /// The cloud's stamp is older than one already matched (time went backwards).
    Late,
}

#[derive(Debug, Clone, PartialEq)]
pub enum SyncEvent<C, I, P> {
    Matched(Matched<C, I, P>),
    Dropped { stamp_ns: u64, reason: DropReason },
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct SyncStats {
    pub matched: u64,
    pub no_image: u64,
    pub no_pose: u64,
    /// Matched without a pose (`require_pose` false): coloured in the camera frame only.
    pub matched_without_pose: u64,
    pub queue_full: u64,
    pub late: u64,
}

pub struct ApproxSync<C, I, P> {
    slop_ns: u64,
    require_pose: bool,
    max_pending: usize,
    clouds: VecDeque<Stamped<C>>,
    images: VecDeque<Stamped<I>>,
    poses: VecDeque<Stamped<P>>,
    /// Whether any pose has arrived (a pose stream exists).
    pose_stream: bool,
    last_matched_ns: Option<u64>,
    pub stats: SyncStats,
}

fn insert_sorted<T>(q: &mut VecDeque<Stamped<T>>, item: Stamped<T>, cap: usize) {
    let at = q.partition_point(|x| x.stamp_ns <= item.stamp_ns);
    q.insert(at, item);
    while q.len() > cap {
        q.pop_front();
    }
}

/// Whether `q` (sorted by stamp) holds an entry stamped within `lo..=hi`.
fn any_within<T>(q: &VecDeque<Stamped<T>>, lo: u64, hi: u64) -> bool {
    let at = q.partition_point(|x| x.stamp_ns < lo);
    q.get(at).is_some_and(|x| x.stamp_ns <= hi)
}

/// The entry nearest `t` within `slop`.
fn nearest<T: Clone>(q: &VecDeque<Stamped<T>>, t: u64, slop: u64) -> Option<Stamped<T>> {
    q.iter().filter(|x| x.stamp_ns.abs_diff(t) <= slop).min_by_key(|x| x.stamp_ns.abs_diff(t)).cloned()
}

impl<C: Clone, I: Clone, P: Clone> ApproxSync<C, I, P> {
    /// Buffers keep at most `max_pending` clouds, `4 * max_pending` images and at least
    /// [`MIN_POSES_KEPT`] poses.
    pub fn new(slop_s: f64, require_pose: bool, max_pending: usize) -> Self {
        ApproxSync {
            slop_ns: (slop_s.max(0.0) * 1e9) as u64,
            require_pose,
            max_pending: max_pending.max(1),
            clouds: VecDeque::new(),
            images: VecDeque::new(),
            poses: VecDeque::new(),
            pose_stream: false,
            last_matched_ns: None,
            stats: SyncStats::default(),
        }
    }

    pub fn push_cloud(&mut self, stamp_ns: u64, value: C) -> Vec<SyncEvent<C, I, P>> {
        let mut events = Vec::new();
        if self.last_matched_ns.is_some_and(|t| stamp_ns < t) {
            self.stats.late += 1;
            events.push(SyncEvent::Dropped { stamp_ns, reason: DropReason::Late });
            return events;
        }
        insert_sorted(&mut self.clouds, Stamped { stamp_ns, value }, usize::MAX);
        // A new cloud can release the one before it (its pose is not coming): match first,
        // then drop what is still over the limit.
        events.extend(self.drain(false));
        while self.clouds.len() > self.max_pending {
            let old = self.clouds.pop_front().expect("non-empty");
            self.stats.queue_full += 1;
            events.push(SyncEvent::Dropped { stamp_ns: old.stamp_ns, reason: DropReason::QueueFull });
        }
        events.extend(self.drain(false));
        events
    }

    pub fn push_image(&mut self, stamp_ns: u64, value: I) -> Vec<SyncEvent<C, I, P>> {
        insert_sorted(&mut self.images, Stamped { stamp_ns, value }, 4 * self.max_pending);
        self.drain(false)
    }

    pub fn push_pose(&mut self, stamp_ns: u64, value: P) -> Vec<SyncEvent<C, I, P>> {
        // Poses are small and can come fast (an arm's 500 Hz): enough to span the time a
        // cloud takes to arrive (a Livox stamps a frame at its start, 100 ms before it is sent).
        insert_sorted(&mut self.poses, Stamped { stamp_ns, value }, (4 * self.max_pending).max(MIN_POSES_KEPT));
        self.pose_stream = true;
        self.drain(false)
    }

    /// Matches what is still pending with what has arrived (end of a bag).
    pub fn flush(&mut self) -> Vec<SyncEvent<C, I, P>> {
        self.drain(true)
    }

    /// Time went back (a bag restarted): the pending clouds are matched with what has arrived,
    /// then matching starts over, keeping the images and poses stamped in `new_timeline` (those
    /// of the new time line that came before its first cloud). Counters carry on.
    pub fn restart(&mut self, new_timeline: std::ops::Range<u64>) -> Vec<SyncEvent<C, I, P>> {
        // Set aside first: draining trims the oldest messages, and the new time line's are.
        let images: VecDeque<_> = self.images.iter().filter(|m| new_timeline.contains(&m.stamp_ns)).cloned().collect();
        let poses: VecDeque<_> = self.poses.iter().filter(|m| new_timeline.contains(&m.stamp_ns)).cloned().collect();
        let events = self.drain(true);
        (self.images, self.poses) = (images, poses);
        self.last_matched_ns = None;
        events
    }

    pub fn slop_ns(&self) -> u64 {
        self.slop_ns
    }

    pub fn pending(&self) -> usize {
        self.clouds.len()
    }

    fn drain(&mut self, flush: bool) -> Vec<SyncEvent<C, I, P>> {
        let mut events = Vec::new();
        while let Some(cloud) = self.clouds.front() {
            let t = cloud.stamp_ns;
            // Decided once a message stamped at or after the cloud has come (none later can be
            // nearer), not counting one stamped implausibly far ahead of it.
            let horizon = t.saturating_add(FUTURE_HORIZON_NS);
            let image_decided = flush || any_within(&self.images, t, horizon);
            // The next cloud gives up on this one's pose, unless it is stamped implausibly far
            // ahead (a clock glitch); two clouds after it do either way (a real gap).
            let next_cloud = self.clouds.get(1).is_some_and(|c| c.stamp_ns <= horizon) || self.clouds.len() > 2;
            let pose_decided = flush
                || any_within(&self.poses, t, horizon)
                || (!self.require_pose && (next_cloud || (!self.pose_stream && self.stats.matched_without_pose >= CAMERA_ONLY_AFTER)));
            if !(image_decided && pose_decided) {
                break;
            }
            let cloud = self.clouds.pop_front().expect("non-empty");
            let image = nearest(&self.images, t, self.slop_ns);
            let pose = nearest(&self.poses, t, self.slop_ns);
            match (image, pose) {
                (None, _) => {
                    self.stats.no_image += 1;
                    events.push(SyncEvent::Dropped { stamp_ns: t, reason: DropReason::NoImageWithinSlop });
                }
                (Some(_), None) if self.require_pose => {
                    self.stats.no_pose += 1;
                    events.push(SyncEvent::Dropped { stamp_ns: t, reason: DropReason::NoPoseWithinSlop });
                }
                (Some(image), pose) => {
                    self.stats.matched += 1;
                    self.stats.matched_without_pose += u64::from(pose.is_none());
                    self.last_matched_ns = Some(t);
                    events.push(SyncEvent::Matched(Matched { cloud, image, pose }));
                }
            }
            // Messages far older than the next pending cloud can no longer match anything.
            let horizon = self.clouds.front().map_or(t, |c| c.stamp_ns).saturating_sub(self.slop_ns);
            while self.images.len() > 1 && self.images[1].stamp_ns < horizon {
                self.images.pop_front();
            }
            while self.poses.len() > 1 && self.poses[1].stamp_ns < horizon {
                self.poses.pop_front();
            }
        }
        events
    }
}
