//! The flat `f32` parameter vector shared by learner, actors and checkpoints, and its layout.
//!
//! All trainable numbers live in one contiguous slice of [`N_PARAMS`] values. Two tanh MLPs
//! and a log-std vector are packed back to back, in this order:
//!
//! | # | group | shape (rows × cols) | len |
//! |---|---|---|---|
//! | 0 | `policy.w1` | 64 × 6 | 384 |
//! | 1 | `policy.b1` | 64 | 64 |
//! | 2 | `policy.w2` | 64 × 64 | 4096 |
//! | 3 | `policy.b2` | 64 | 64 |
//! | 4 | `policy.w3` | 6 × 64 | 384 |
//! | 5 | `policy.b3` | 6 | 6 |
//! | 6 | `policy.log_std` | 6 | 6 |
//! | 7 | `value.w1` | 64 × 6 | 384 |
//! | 8 | `value.b1` | 64 | 64 |
//! | 9 | `value.w2` | 64 × 64 | 4096 |
//! | 10 | `value.b2` | 64 | 64 |
//! | 11 | `value.w3` | 1 × 64 | 64 |
//! | 12 | `value.b3` | 1 | 1 |
//!
//! A weight matrix `W` of shape `out × in` maps a layer input `x` (length `in`) to
//! `W·x + b` (length `out`), as torch's `nn.Linear.weight` does. It is stored
//! **column-major** (nalgebra's order): element `(i, j)` (output `i`, input `j`) is at
//! `offset + i + j·out`. Note that this is the transpose of torch's row-major memory order, so
//! copying weights from torch means `weight.T.flatten()` (or `weight.flatten(order="F")`).
//!
//! The policy computes the action mean `μ(o) = W3·tanh(W2·tanh(W1·o + b1) + b2) + b3` (no
//! squashing of the head) and a state-independent standard deviation `exp(log_std)`; the value
//! net has the same shape with one output. Observations are `[e_x, e_vx, e_θ, e_ω, e_y, e_vy]`
//! ([`crate::OBS_DIM`]), actions one entry per gain ([`crate::ACT_DIM`]).
//!
//! Any change to this table must change [`LAYOUT_ID`], which headers and checkpoints carry so
//! that parameters are never read with the wrong layout.

use crate::{ACT_DIM, OBS_DIM};

/// Width of both hidden layers of both networks.
pub const HIDDEN: usize = 64;

/// One contiguous parameter group inside the flat vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Group {
    /// Name for diagnostics, e.g. `"policy.w2"`.
    pub name: &'static str,
    /// Index of the first element in the flat vector.
    pub offset: usize,
    /// Number of rows (`out` of a weight matrix; the length of a vector).
    pub rows: usize,
    /// Number of columns (`in` of a weight matrix; 1 for a vector).
    pub cols: usize,
}

impl Group {
    const fn new(name: &'static str, offset: usize, rows: usize, cols: usize) -> Self {
        Self {
            name,
            offset,
            rows,
            cols,
        }
    }

    /// Number of elements, `rows · cols`.
    pub const fn len(&self) -> usize {
        self.rows * self.cols
    }

    /// `true` if the group holds no element (never the case in [`LAYOUT`]).
    pub const fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// One past the last element.
    pub const fn end(&self) -> usize {
        self.offset + self.len()
    }

    /// The index range of this group in the flat vector.
    pub const fn range(&self) -> core::ops::Range<usize> {
        self.offset..self.end()
    }

    /// The same group `by` elements earlier: its place in a slice of the flat vector that
    /// starts at parameter `by`.
    ///
    /// # Panics
    /// If `by` exceeds the offset (at compile time in a `const`).
    pub const fn shifted_down(&self, by: usize) -> Self {
        assert!(
            by <= self.offset,
            "a group shifted before the vector's start"
        );
        Self {
            offset: self.offset - by,
            ..*self
        }
    }

    /// Index of element `(row, col)` in the flat vector (column-major).
    #[inline]
    pub const fn index(&self, row: usize, col: usize) -> usize {
        self.offset + row + col * self.rows
    }
}

/// The groups of one three-layer tanh MLP (`in → 64 → 64 → out`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MlpLayout {
    /// First layer weights, `64 × in`.
    pub w1: Group,
    /// First layer bias, `64`.
    pub b1: Group,
    /// Second layer weights, `64 × 64`.
    pub w2: Group,
    /// Second layer bias, `64`.
    pub b2: Group,
    /// Output layer weights, `out × 64`.
    pub w3: Group,
    /// Output layer bias, `out`.
    pub b3: Group,
}

impl MlpLayout {
    const fn new(prefix: [&'static str; 6], start: usize, input: usize, output: usize) -> Self {
        let w1 = Group::new(prefix[0], start, HIDDEN, input);
        let b1 = Group::new(prefix[1], w1.end(), HIDDEN, 1);
        let w2 = Group::new(prefix[2], b1.end(), HIDDEN, HIDDEN);
        let b2 = Group::new(prefix[3], w2.end(), HIDDEN, 1);
        let w3 = Group::new(prefix[4], b2.end(), output, HIDDEN);
        let b3 = Group::new(prefix[5], w3.end(), output, 1);
        Self {
            w1,
            b1,
            w2,
            b2,
            w3,
            b3,
        }
    }

    /// Input width.
    pub const fn input(&self) -> usize {
        self.w1.cols
    }

    /// Output width.
    pub const fn output(&self) -> usize {
        self.w3.rows
    }

    /// The six groups in storage order.
    pub const fn groups(&self) -> [Group; 6] {
        [self.w1, self.b1, self.w2, self.b2, self.w3, self.b3]
    }

    /// Index range covering the whole network.
    pub const fn range(&self) -> core::ops::Range<usize> {
        self.w1.offset..self.b3.end()
    }

    /// The same network `by` elements earlier ([`Group::shifted_down`] of every group): its
    /// layout in a slice of the flat vector that starts at parameter `by`.
    pub const fn shifted_down(&self, by: usize) -> Self {
        Self {
            w1: self.w1.shifted_down(by),
            b1: self.b1.shifted_down(by),
            w2: self.w2.shifted_down(by),
            b2: self.b2.shifted_down(by),
            w3: self.w3.shifted_down(by),
            b3: self.b3.shifted_down(by),
        }
    }
}

/// Offsets and shapes of every parameter group; the one instance is [`LAYOUT`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ParamLayout {
    /// Policy network, `6 → 64 → 64 → 6` (the action mean).
    pub policy: MlpLayout,
    /// State-independent log standard deviation of the Gaussian policy, `6`.
    pub log_std: Group,
    /// Value network, `6 → 64 → 64 → 1`.
    pub value: MlpLayout,
}

impl ParamLayout {
    const fn build() -> Self {
        let policy = MlpLayout::new(
            [
                "policy.w1",
                "policy.b1",
                "policy.w2",
                "policy.b2",
                "policy.w3",
                "policy.b3",
            ],
            0,
            OBS_DIM,
            ACT_DIM,
        );
        let log_std = Group::new("policy.log_std", policy.b3.end(), ACT_DIM, 1);
        let value = MlpLayout::new(
            [
                "value.w1", "value.b1", "value.w2", "value.b2", "value.w3", "value.b3",
            ],
            log_std.end(),
            OBS_DIM,
            1,
        );
        Self {
            policy,
            log_std,
            value,
        }
    }

    /// All 13 groups in storage order (policy w1…b3, log_std, value w1…b3).
    pub const fn groups(&self) -> [Group; 13] {
        let p = self.policy.groups();
        let v = self.value.groups();
        [
            p[0],
            p[1],
            p[2],
            p[3],
            p[4],
            p[5],
            self.log_std,
            v[0],
            v[1],
            v[2],
            v[3],
            v[4],
            v[5],
        ]
    }

    /// Total number of parameters.
    pub const fn len(&self) -> usize {
        self.value.b3.end()
    }

    /// `true` if there are no parameters (never the case).
    pub const fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Index range of the parameters the actors need for the action mean and the std
    /// (policy net and log_std; the value net follows it).
    pub const fn policy_range(&self) -> core::ops::Range<usize> {
        0..self.log_std.end()
    }
}

/// The parameter layout.
pub const LAYOUT: ParamLayout = ParamLayout::build();

/// Number of `f32` values in the flat parameter vector (9677).
pub const N_PARAMS: usize = LAYOUT.len();

/// Human-readable description of the layout; [`LAYOUT_ID`] is its FNV-1a hash.
pub const LAYOUT_DESCRIPTION: &str = "quadgain params v1: f32, column-major W (out x in); \
policy 6-64-64-6 tanh (w1,b1,w2,b2,w3,b3), log_std[6]; value 6-64-64-1 tanh (w1,b1,w2,b2,w3,b3)";

/// Fingerprint of the layout, carried by message headers and checkpoints.
///
/// FNV-1a (64 bit) of [`LAYOUT_DESCRIPTION`] mixed with every group's offset and shape, so any
/// change of order, shape or description changes it.
pub const LAYOUT_ID: u64 = layout_id(&LAYOUT);

const fn fnv1a(mut hash: u64, bytes: &[u8]) -> u64 {
    let mut i = 0;
    while i < bytes.len() {
        hash ^= bytes[i] as u64;
        hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
        i += 1;
    }
    hash
}

const fn layout_id(layout: &ParamLayout) -> u64 {
    let mut hash = fnv1a(0xcbf2_9ce4_8422_2325, LAYOUT_DESCRIPTION.as_bytes());
    let groups = layout.groups();
    let mut g = 0;
    while g < groups.len() {
        hash = fnv1a(hash, groups[g].name.as_bytes());
        hash = fnv1a(hash, &(groups[g].offset as u64).to_le_bytes());
        hash = fnv1a(hash, &(groups[g].rows as u64).to_le_bytes());
        hash = fnv1a(hash, &(groups[g].cols as u64).to_le_bytes());
        g += 1;
    }
    hash
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn groups_are_contiguous_and_sum_to_n_params() {
        let mut next = 0;
        for g in LAYOUT.groups() {
            assert_eq!(g.offset, next, "{} does not follow its predecessor", g.name);
            next = g.end();
        }
        assert_eq!(next, N_PARAMS);
        // 6·64+64 + 64·64+64 + 64·6+6 + 6 = 5004 policy; 6·64+64 + 64·64+64 + 64+1 = 4673 value.
        assert_eq!(LAYOUT.policy_range().end, 5004);
        assert_eq!(N_PARAMS, 5004 + 4673);
    }

    #[test]
    fn index_is_column_major() {
        let w3 = LAYOUT.policy.w3; // 6 × 64
        assert_eq!(w3.index(0, 0), w3.offset);
        assert_eq!(w3.index(1, 0), w3.offset + 1);
        assert_eq!(w3.index(0, 1), w3.offset + 6);
        assert_eq!(w3.index(5, 63), w3.end() - 1);
    }

    #[test]
    fn layout_id_is_stable_and_nonzero() {
        // Recomputing gives the same value; a different description would not.
        assert_eq!(LAYOUT_ID, layout_id(&LAYOUT));
        assert_ne!(LAYOUT_ID, 0);
        assert_ne!(
            fnv1a(0xcbf2_9ce4_8422_2325, b"a"),
            fnv1a(0xcbf2_9ce4_8422_2325, b"b")
        );
    }
}
