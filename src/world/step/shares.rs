//! Sharing a stage among threads: the team, each thread's share of whole blocks, and the
//! splitting of arrays along those shares.

use std::sync::{Arc, Mutex};

use super::super::{Team, World};
use crate::math::Dim;

/// Grains per rayon task in the element-wise loops.
const MIN_LEN: usize = 1024;

impl<D: Dim> World<D> {
    fn use_threads(&self) -> bool {
        self.parallel && rayon::current_num_threads() > 1
    }

    /// The team that shares a step's work: as many threads as the pool has, or none (this
    /// thread alone) for one thread or a small world.
    pub(super) fn team(&mut self) -> Option<Arc<Team>> {
        if !(self.use_threads() && self.grains.len() >= 2 * MIN_LEN) {
            return None;
        }
        let want = rayon::current_num_threads();
        if self.team.0.as_ref().map(|t| t.size()) != Some(want) {
            self.team.0 = Some(Arc::new(Team::new(want)));
        }
        self.team.0.clone()
    }
}

/// Grain boundaries of each of `threads` shares of `n` grains: whole blocks of `block` grains,
/// as equal in number as possible, so that a thread handles the same grains in every stage of
/// a step and they stay in its cache. Which thread computes what never changes a result.
pub(super) fn shares(threads: usize, n: usize, block: usize) -> Vec<usize> {
    let bsz = if block > 0 {
        block
    } else {
        super::super::neighbours::block_size(n)
    };
    let blocks = n.div_ceil(bsz).max(1);
    let t = threads.clamp(1, blocks);
    (0..=t).map(|k| ((k * blocks / t) * bsz).min(n)).collect()
}

/// `s` cut at `bounds` (from `shares`) into consecutive pieces.
pub(super) fn split_mut<'a, X>(mut s: &'a mut [X], bounds: &[usize]) -> Vec<&'a mut [X]> {
    let mut out = Vec::with_capacity(bounds.len().saturating_sub(1));
    for w in bounds.windows(2) {
        let (a, r) = std::mem::take(&mut s).split_at_mut(w[1] - w[0]);
        out.push(a);
        s = r;
    }
    out
}

/// Run `f(t)` once on each member t of the team, or `f(0)` here without one.
pub(super) fn on_each_thread<R: Send>(
    team: Option<&Team>,
    f: impl Fn(usize) -> R + Sync,
) -> Vec<R> {
    match team {
        Some(team) => team.run_collect(f),
        None => vec![f(0)],
    }
}

/// Threads in a team (1 without one).
pub(super) fn size_of(team: &Option<Arc<Team>>) -> usize {
    team.as_ref().map_or(1, |t| t.size())
}

/// Take share `t` out of its slot (each share is taken by exactly one thread).
pub(super) fn take_share<X>(parts: &[Mutex<Option<X>>], t: usize) -> Option<X> {
    parts
        .get(t)?
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .take()
}
