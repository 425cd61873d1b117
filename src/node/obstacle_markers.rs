//! When the obstacle markers (`~/obstacle_markers`, `markers.*`) go out: thousands of
//! ellipsoids, the node's heaviest output, so at most once per period of scan time; the newest
//! map's once the scans stop coming; and one deleting array when they are turned off.

use std::time::Instant;

#[derive(Debug, Clone, Default)]
pub struct ObstacleMarkerThrottle {
    /// Stamp (ns) of the map update whose obstacles went out last; None: the next one sends.
    sent_at: Option<u64>,
    /// Ellipsoids are on display: an array of them went out after the last deleting one.
    shown: bool,
    /// A map update since then whose obstacles did not go out: its stamp, and when it came.
    pending: Option<(u64, Instant)>,
}

impl ObstacleMarkerThrottle {
    /// Whether the map update stamped `stamp_ns` sends the obstacle markers: the first one, then
    /// once `period_s` of scan time has passed or the stamps went back (a bag restarted). With
    /// `publish` false, once more (the array that deletes them, `shown` being cleared), then never.
    pub fn due(&mut self, stamp_ns: u64, publish: bool, period_s: f64) -> bool {
        if !publish {
            (self.sent_at, self.pending) = (None, None);
            return std::mem::take(&mut self.shown);
        }
        let period_ns = (period_s * 1e9).round() as u64;
        let due = self.sent_at.is_none_or(|at| stamp_ns < at || stamp_ns - at >= period_ns);
        if due {
            (self.sent_at, self.shown, self.pending) = (Some(stamp_ns), true, None);
        } else {
            self.pending = Some((stamp_ns, Instant::now()));
        }
        due
    }

    /// The map was cleared: the next map update sends, and, should none come, what is shown is
    /// pending (the cleared map replaces it).
    pub fn reset(&mut self) {
        if self.shown && self.pending.is_none() {
            self.pending = self.sent_at.map(|at| (at, Instant::now()));
        }
        self.sent_at = None;
    }

    /// The stamp of the newest map update whose obstacles did not go out, once it is
    /// `idle_s` old (no map update since; the node calls this while it waits for scans), taken
    /// as sent.
    pub fn idle(&mut self, idle_s: f64) -> Option<u64> {
        let (_, since) = self.pending?;
        (since.elapsed().as_secs_f64() >= idle_s).then(|| self.take_pending()).flatten()
    }

    /// [`Self::idle`] whatever the time (a bag's end, the node's shutdown).
    pub fn take_pending(&mut self) -> Option<u64> {
        let (stamp, _) = self.pending.take()?;
        (self.sent_at, self.shown) = (Some(stamp), true);
        Some(stamp)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    #[test]
    fn at_most_once_a_period_then_the_newest_when_the_scans_stop() {
        let mut t = ObstacleMarkerThrottle::default();
        let sent: Vec<bool> = [0, S / 2, S, 3 * S / 2, 2 * S + 1].iter().map(|&s| t.due(100 * S + s, true, 1.0)).collect();
        assert_eq!(sent, [true, false, true, false, true]);
        assert_eq!(t.take_pending(), None, "the last update went out");
        assert!(!t.due(102 * S + S / 2, true, 1.0));
        assert_eq!(t.idle(3600.0), None, "not idle long enough");
        assert_eq!(t.idle(0.0), Some(102 * S + S / 2));
        assert_eq!(t.idle(0.0), None, "taken");
        // Stamps going back (a bag restarted) send at once.
        assert!(t.due(5 * S, true, 1.0));
        // Period 0: every update.
        assert!(t.due(5 * S, true, 0.0) && t.due(5 * S, true, 0.0));
    }

    #[test]
    fn turned_off_deletes_once_and_a_reset_sends_the_cleared_map() {
        let mut t = ObstacleMarkerThrottle::default();
        assert!(!t.due(S, false, 1.0), "off from the start: nothing to delete");
        assert!(t.due(2 * S, true, 1.0));
        // A reset, then turned off before the next update: the shown ellipsoids still go.
        t.reset();
        assert!(t.due(2 * S + 1, false, 1.0), "the deleting array");
        assert!(!t.due(2 * S + 2, false, 1.0) && !t.due(9 * S, false, 1.0), "then nothing");
        assert_eq!(t.take_pending(), None);
        // On again: at once.
        assert!(t.due(9 * S + 1, true, 1.0));
        // A reset sends at the next update, within the period too.
        t.reset();
        assert!(t.due(9 * S + 2, true, 1.0));
        // A reset with no update after it: the cleared map is pending.
        t.reset();
        assert_eq!(t.take_pending(), Some(9 * S + 2));
    }
}
