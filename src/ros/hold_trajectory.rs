//! The hold's braking trajectory must reach the controller. It is written once, on entering a hold; the
//! node's reliable publishers refuse a write at once when their send window is full (a slow
//! subscriber), so that the control loop never blocks, and a refused write is tried again at the next
//! tick, from that tick's braking state, until one goes out. Leaving the hold arms it for the next one
//! (a hold left unsent is replaced by the next plan's trajectory).

/// Where the hold's trajectory stands: written for this hold or not, and how many writes were refused.
#[derive(Default)]
pub struct HoldTrajectory {
    written: bool,
    refused: u32,
}

impl HoldTrajectory {
    /// One control tick: while `holding` and not yet written, calls `write` (true when the write went
    /// out). Returns the count of refused writes when a write goes out after refusals (for a warning),
    /// else None.
    pub fn tick(&mut self, holding: bool, write: impl FnOnce() -> bool) -> Option<u32> {
        if !holding {
            *self = Self::default(); // a hold left unsent is replaced by the next plan's trajectory
            return None;
        }
        if self.written {
            return None;
        }
        if !write() {
            self.refused += 1;
            return None;
        }
        self.written = true;
        let refused = std::mem::take(&mut self.refused);
        (refused > 0).then_some(refused)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_refused_write_is_tried_again_each_tick_until_one_goes_out_then_not_again() {
        let mut hold = HoldTrajectory::default();
        let mut writes = 0;
        let mut tick = |holding: bool, accept: bool| {
            hold.tick(holding, || {
                writes += 1;
                accept
            })
        };
        let results = [tick(false, true), tick(true, false), tick(true, false), tick(true, true), tick(true, true)];
        assert_eq!(results[0], None, "no write outside a hold");
        assert_eq!(results[1..3], [None, None], "refused writes");
        assert_eq!(results[3], Some(2), "the third write went out after two refusals");
        assert_eq!(results[4], None, "written once per hold");
        assert_eq!(writes, 3);
    }

    #[test]
    fn leaving_the_hold_arms_the_next_one_and_an_unsent_count_does_not_carry_over() {
        let mut hold = HoldTrajectory::default();
        assert_eq!(hold.tick(true, || false), None);
        assert_eq!(hold.tick(false, || unreachable!("no write outside a hold")), None);
        let mut wrote = false;
        let refused = hold.tick(true, || {
            wrote = true;
            true
        });
        assert!(wrote, "a new hold writes its trajectory");
        assert_eq!(refused, None, "the hold before's refusal is not counted against this one");
    }
}
