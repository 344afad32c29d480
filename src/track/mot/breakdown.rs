//! Where the misses are: recall of one evaluation split by the ground truth's distance
//! from the sensor (the frame's origin) and by whether the object is parked or moving.
//!
//! A roadside sensor's misses are not spread evenly: a car beside a pole is seen from
//! above, one 35 m away is a ring or two across its roof, and a car parked before the
//! first rotation is background from the start. [`Breakdown`] counts the scored
//! ground-truth boxes and their matches ([`Tally`]) in [`RANGE_BANDS`] and per
//! trajectory motion ([`PARKED_M`]), so `cyolo track-eval` says which of them a change
//! moved.

use serde::{Deserialize, Serialize};

/// Upper edges (m) of the range bands but the last: 0–10, 10–20, 20–30 and 30 m on.
pub const RANGE_EDGES_M: [f32; 3] = [10.0, 20.0, 30.0];

/// Names of the range bands, in order.
pub const RANGE_BANDS: [&str; 4] = ["0–10 m", "10–20 m", "20–30 m", "30 m+"];

/// A ground-truth trajectory whose BEV centre stays within this of where it was first
/// scored, over the whole sequence, is parked (m).
pub const PARKED_M: f32 = 1.0;

/// Scored ground-truth boxes and how many of them were matched.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Tally {
    /// Ground-truth boxes.
    pub gt: u64,
    /// Of them, matched.
    pub matches: u64,
}

impl Tally {
    /// Matched over all (`None` without ground truth).
    pub fn recall(&self) -> Option<f64> {
        (self.gt > 0).then(|| self.matches as f64 / self.gt as f64)
    }

    fn add(&mut self, o: &Tally) {
        self.gt += o.gt;
        self.matches += o.matches;
    }

    fn count(&mut self, matched: bool) {
        self.gt += 1;
        self.matches += u64::from(matched);
    }
}

/// Recall by range band and by motion (see the module docs).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Breakdown {
    /// Per [`RANGE_BANDS`] band, by the box's BEV distance from the origin.
    pub range: [Tally; 4],
    /// Boxes of parked trajectories ([`PARKED_M`]).
    pub parked: Tally,
    /// Boxes of the other trajectories.
    pub moving: Tally,
}

/// The index into [`RANGE_BANDS`] of a BEV distance `r` (m).
pub fn range_band(r: f32) -> usize {
    RANGE_EDGES_M.iter().take_while(|&&e| r >= e).count()
}

impl Breakdown {
    /// Adds `o` to this breakdown.
    pub fn add(&mut self, o: &Breakdown) {
        for (a, b) in self.range.iter_mut().zip(&o.range) {
            a.add(b);
        }
        self.parked.add(&o.parked);
        self.moving.add(&o.moving);
    }

    /// Counts one scored box at BEV `(x, y)`.
    pub(super) fn count_box(&mut self, x: f32, y: f32, matched: bool) {
        self.range[range_band(x.hypot(y))].count(matched);
    }

    /// Counts a finished trajectory: `present` boxes, `matched` of them, parked or not.
    pub(super) fn count_trajectory(&mut self, present: u64, matched: u64, parked: bool) {
        let t = if parked {
            &mut self.parked
        } else {
            &mut self.moving
        };
        t.add(&Tally {
            gt: present,
            matches: matched,
        });
    }
}

/// A trajectory's spread: where it was first scored and how far it went from there.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Spread {
    first: Option<[f32; 2]>,
    max_m: f32,
}

impl Spread {
    /// Notes one scored position.
    pub(super) fn see(&mut self, x: f32, y: f32) {
        match self.first {
            None => self.first = Some([x, y]),
            Some([fx, fy]) => self.max_m = self.max_m.max((x - fx).hypot(y - fy)),
        }
    }

    /// Whether the trajectory is parked ([`PARKED_M`]).
    pub(super) fn parked(&self) -> bool {
        self.max_m < PARKED_M
    }
}

/// A Markdown table of recall (matched / boxes) per row, by range band and motion.
pub fn markdown_breakdown(rows: &[(String, Breakdown)]) -> String {
    let cell = |t: &Tally| match t.recall() {
        Some(r) => format!("{r:.3} ({} / {})", t.matches, t.gt),
        None => "—".to_string(),
    };
    let mut s = String::from("| class |");
    for b in RANGE_BANDS {
        s.push_str(&format!(" {b} |"));
    }
    s.push_str(" parked | moving |\n|---|---|---|---|---|---|---|\n");
    for (name, b) in rows {
        s.push_str(&format!("| {name} |"));
        for t in b.range.iter().chain([&b.parked, &b.moving]) {
            s.push_str(&format!(" {} |", cell(t)));
        }
        s.push('\n');
    }
    s
}
