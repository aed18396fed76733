//! The fused step of [`BatchFilter`]: the step's emissions described as a factor per view and lane
//! (with the detected cells' own factors as exceptions), then one sweep over the support in state order
//! that normalises each old row into the ring a little ahead, gathers each new row from its
//! predecessors there, applies the views that hold its cell, adds it to its type's sums and drops it
//! from the support when every lane zeroed it; and the inlined kernels of that sweep.
//!
//! Not for: the plain path (`batch_filter`'s step, which applies the single filter's emission updates)
//! or reading a belief out.

use std::vec::Vec;

use super::storage::StateSet;
use super::BatchFilter;
use crate::filter::{FilterError, SensorObservation};
use crate::model::{InViewEmission, Model};
use crate::ViewAction;

impl BatchFilter<'_> {
    /// Turns the step's observations into factors for [`predict`](Self::predict): per active sensor
    /// (ranked by first appearance) and view, a factor per lane (`1` for the lanes not looking there);
    /// the detected cells' own factors as exceptions; the lanes a detection collapses onto a cell; and
    /// the shared factors' logarithms. `false` when the plain path must apply them instead: a dense
    /// emission, a lane that collapses onto two cells (it is impossible, and the plain path says so), or
    /// a lane whose sensors come in another order than the step's ranks (the factors of one state would
    /// be multiplied in another order than the single filter's).
    pub(super) fn describe_emissions(&mut self, observations: &[(usize, SensorObservation)]) -> Result<bool, (usize, FilterError)> {
        let (model, step, lanes) = (self.model, self.steps, self.lanes);
        for &sensor in &self.observed {
            self.rank[sensor] = u32::MAX;
        }
        self.observed.clear();
        self.factors.clear();
        self.exceptions.clear();
        self.collapsed.clear();
        self.collapsed_at.fill(usize::MAX);
        self.last_rank.fill(u32::MAX);
        self.zeroing = false;
        for &(lane, o) in observations {
            if o.sensor >= model.sensors().len() {
                return Err((lane, FilterError::UnknownSensor { step, sensor: o.sensor }));
            }
            let emission = model.emission_in_view(o.sensor, o.action, o.observation).map_err(|source| (lane, FilterError::OutsideView { step, source }))?;
            if self.rank[o.sensor] == u32::MAX {
                self.rank[o.sensor] = self.observed.len() as u32;
                self.observed.push(o.sensor);
                self.factors.resize(self.factors.len() + ViewAction::COUNT * lanes, 1.0);
            }
            let rank = self.rank[o.sensor];
            if self.last_rank[lane] != u32::MAX && rank <= self.last_rank[lane] {
                return Ok(false);
            }
            self.last_rank[lane] = rank;
            let view = rank * ViewAction::COUNT as u32 + o.action.index() as u32;
            match emission {
                InViewEmission::Scale { miss, hit, shared, .. } => {
                    self.factors[view as usize * lanes + lane] = miss;
                    self.zeroing |= miss == 0.0 || hit.is_some_and(|(_, h)| h == 0.0);
                    if let Some((cell, h)) = hit {
                        self.exceptions.push(Exception { cell: cell as u32, view, lane: lane as u32, factor: h });
                    }
                    if shared != 1.0 {
                        self.shared_log2[lane] += shared.log2();
                    }
                }
                InViewEmission::Collapse { cell, detection } => {
                    self.zeroing = true;
                    match self.collapsed_at[lane] {
                        usize::MAX => {
                            self.collapsed_at[lane] = cell;
                            self.collapsed.push(lane);
                        }
                        c if c == cell => {}
                        _ => return Ok(false),
                    }
                    self.exceptions.push(Exception { cell: cell as u32, view, lane: lane as u32, factor: detection });
                }
                InViewEmission::Dense(_) => return Ok(false),
            }
        }
        self.exceptions.sort_unstable_by_key(|e| (e.cell, e.view, e.lane));
        Ok(true)
    }

    /// Advances the support and the beliefs one step of the chain. With `fused`, also applies the
    /// step's emissions ([`describe_emissions`](Self::describe_emissions)) to each new row as it is
    /// made, sums the totals and prunes the rows every lane zeroed, in the same pass.
    #[inline(always)]
    pub(super) fn predict(&mut self, fused: bool) {
        let (model, lanes, active) = (self.model, self.lanes, self.active);
        // Up to a whole vector of lanes: the lanes past `active` (free, or a pass's last) cost nothing
        // more there, and they gather zeros (see `reset_with`) or numbers nobody reads.
        let width = active.next_multiple_of(4).min(lanes);
        let mut next = std::mem::replace(&mut self.next_support, StateSet::new(0));
        next.clear();
        let mut live = std::mem::replace(&mut self.live, StateSet::new(0));
        live.clear();
        for s in self.support.iter() {
            for &t in model.transitions(s).0 {
                next.insert(t as usize);
            }
        }
        let (alpha, ring, support, rows, inverse) = (&mut self.alpha, &mut self.ring, &self.support, &mut self.rows, &self.inverse[..width]);
        let (ring_rows, reach_back, floor) = (self.ring_rows, self.reach_back, self.floor);
        let mut ahead = support.iter().peekable();
        let (collapsed, collapsed_at, sums, zeroing) = (&self.collapsed, &self.collapsed_at, &mut self.type_lanes, self.zeroing);
        let (rank, factors, exceptions, saved, order) = (&self.rank, &self.factors, &self.exceptions, &mut self.saved, &mut self.order);
        let nf = model.free_cell_count();
        sums.fill(0.0);
        for (i, word) in next.words.iter_mut().enumerate() {
            let mut bits = *word;
            while bits != 0 {
                let b = bits.trailing_zeros();
                bits &= bits - 1;
                let t = i * 64 + b as usize;
                // Every old row `t` may read (and old row `t` itself) is normalised into the ring first,
                // so the new row can be written over the old one while both are in cache.
                while let Some(&s) = ahead.peek() {
                    if s > t + reach_back {
                        break;
                    }
                    if normalise_row(&alpha[s * lanes..s * lanes + width], inverse, floor, &mut ring[s % ring_rows * lanes..][..width]) {
                        live.insert(s);
                    }
                    ahead.next();
                }
                // A predecessor that passes no mass on in any lane (outside the support, or at most the
                // floor in every lane) is skipped, and the single filter adds nothing for it either; a
                // state none passes mass to leaves the support. The first term is stored, not added to
                // zero, which rounds the same.
                predecessor_rows(model, t, &live, ring_rows, lanes, rows);
                if rows.is_empty() {
                    *word &= !(1u64 << b);
                    continue;
                }
                let ring = &*ring;
                let out = &mut alpha[t * lanes..t * lanes + width];
                if !fused {
                    gather_rows::<false, false>(ring, rows, out, &mut []);
                    continue;
                }
                // The views of the step's sensors that hold this cell, in the order each lane's
                // observations come (a lane's factor is 1 in the views it does not look through, and
                // multiplying by 1 is exact).
                let (cell, z) = (t % nf, t / nf);
                observed_views(model, cell, rank, order);
                let type_sums = &mut sums[z * lanes..z * lanes + width];
                // Most states: no emission, so the row is summed as it is made. Its predecessors in the
                // support have mass (rows without are pruned where they are made), so it has mass too
                // unless an emission zeroes it; pruning is only looked for then (a row whose mass
                // underflows keeps its bit, which a set bit may).
                if order.is_empty() && collapsed.is_empty() {
                    if !zeroing {
                        gather_rows::<true, false>(ring, rows, out, type_sums);
                    } else if !gather_rows::<true, true>(ring, rows, out, type_sums) {
                        *word &= !(1u64 << b);
                    }
                    continue;
                }
                gather_rows::<false, false>(ring, rows, out, &mut []);
                order.sort_unstable();
                apply_views(out, order, factors, exceptions, saved, cell as u32, lanes);
                // A collapsed lane is zero on every state but its detected cell's.
                for &lane in collapsed.iter() {
                    if collapsed_at[lane] != cell {
                        out[lane] = 0.0;
                    }
                }
                if !add_to_sums(type_sums, out, zeroing) {
                    *word &= !(1u64 << b);
                }
            }
        }
        drop(ahead);
        self.live = live;
        self.next_support = std::mem::replace(&mut self.support, next);
    }
}

/// `out[e] = row[e] · inverse[e]`, or 0 where that is at most `floor`: an old row as the single
/// filter's normalised belief passes it on. Tells whether any lane passes mass on.
#[inline(always)]
fn normalise_row(row: &[f64], inverse: &[f64], floor: f64, out: &mut [f64]) -> bool {
    // The bits of non-negative numbers are all zero only for +0, and an OR of them vectorises.
    let mut bits = 0u64;
    for ((o, &a), &inv) in out.iter_mut().zip(row).zip(inverse) {
        let v = a * inv;
        let v = if v <= floor { 0.0 } else { v };
        *o = v;
        bits |= v.to_bits();
    }
    bits != 0
}

/// The predecessors of state `t` that pass mass on (`live`), as the offsets of their normalised rows
/// in the ring (`ring_rows` rows of `lanes`) and their probabilities of moving to `t`, into `rows`.
/// A predecessor lies within the ring's span of `t`, so its slot is `t`'s slot moved by their distance
/// and wrapped once: one division per state instead of one per predecessor.
#[inline(always)]
fn predecessor_rows(model: &Model, t: usize, live: &StateSet, ring_rows: usize, lanes: usize, rows: &mut Vec<(usize, f64)>) {
    rows.clear();
    let slot = t % ring_rows;
    let (from, p) = model.predecessors(t);
    for (&s, &p) in from.iter().zip(p) {
        let s = s as usize;
        if live.contains(s) {
            let mut at = (slot + s).wrapping_sub(t);
            if at >= ring_rows {
                at = if s > t { at - ring_rows } else { at.wrapping_add(ring_rows) };
            }
            rows.push((at * lanes, p));
        }
    }
}

/// Into `order`, the views of the step's observed sensors (`rank · ViewAction::COUNT + view`, see
/// [`BatchFilter::describe_emissions`]) that hold free cell `cell`.
#[inline(always)]
fn observed_views(model: &Model, cell: usize, rank: &[u32], order: &mut Vec<u32>) {
    order.clear();
    for &(sensor, action) in model.views_covering(cell) {
        let r = rank[sensor as usize];
        if r != u32::MAX {
            order.push(r * ViewAction::COUNT as u32 + action.index() as u32);
        }
    }
}

/// Adds the new row `out` to its type's sums, lane by lane. With `zeroing` (an emission may have
/// zeroed the row), whether any lane kept mass in it; without, the row has mass.
#[inline(always)]
fn add_to_sums(type_sums: &mut [f64], out: &[f64], zeroing: bool) -> bool {
    if !zeroing {
        for (u, &a) in type_sums.iter_mut().zip(out.iter()) {
            *u += a;
        }
        return true;
    }
    let mut any = false;
    for (u, &a) in type_sums.iter_mut().zip(out.iter()) {
        *u += a;
        any |= a != 0.0;
    }
    any
}

/// Multiplies the new row `out` of a state on free cell `cell` by the factor of each view of `order`
/// (ascending: the order of the lanes' observations) in every lane, but by an [`Exception`]'s own
/// factor in its lane; `saved` is scratch.
#[inline(always)]
fn apply_views(out: &mut [f64], order: &[u32], factors: &[f64], exceptions: &[Exception], saved: &mut Vec<f64>, cell: u32, lanes: usize) {
    let width = out.len();
    for &view in order {
        let factor = &factors[view as usize * lanes..view as usize * lanes + width];
        let here = if exceptions.is_empty() {
            &exceptions[..0]
        } else {
            let from = exceptions.partition_point(|e| (e.cell, e.view) < (cell, view));
            let to = from + exceptions[from..].partition_point(|e| (e.cell, e.view) == (cell, view));
            &exceptions[from..to]
        };
        saved.clear();
        saved.extend(here.iter().map(|e| out[e.lane as usize]));
        for (o, &f) in out.iter_mut().zip(factor) {
            *o *= f;
        }
        for (e, &v) in here.iter().zip(saved.iter()) {
            out[e.lane as usize] = v * e.factor;
        }
    }
}

/// A detected cell's own factor: in view `view` (rank · `ViewAction::COUNT` + view index, of
/// [`BatchFilter::describe_emissions`]), lane `lane`'s states on free cell `cell` are multiplied by
/// `factor` instead of the view's factor for the lane.
#[derive(Clone, Copy, Debug)]
pub(super) struct Exception {
    cell: u32,
    view: u32,
    lane: u32,
    factor: f64,
}

/// `out[e] = Σ_k ring[rows[k].0 + e] · rows[k].1`: each normalised row times its transition
/// probability, the terms added in order to the first product, lane by lane; `rows` is not empty.
/// Blocks of lanes are summed in registers, every row read once per block. With `SUM`, also adds `out`
/// to `sums`; with `CHECK` too, tells whether any lane is not zero (else `false`; without `CHECK`,
/// `false` always).
#[inline(always)]
fn gather_rows<const SUM: bool, const CHECK: bool>(ring: &[f64], rows: &[(usize, f64)], out: &mut [f64], sums: &mut [f64]) -> bool {
    let lanes = out.len();
    let (mut lane, mut any) = (0, false);
    while lane + 16 <= lanes {
        any |= gather_block::<16, SUM, CHECK>(ring, rows, lane, out, sums);
        lane += 16;
    }
    while lane + 4 <= lanes {
        any |= gather_block::<4, SUM, CHECK>(ring, rows, lane, out, sums);
        lane += 4;
    }
    while lane < lanes {
        any |= gather_block::<1, SUM, CHECK>(ring, rows, lane, out, sums);
        lane += 1;
    }
    any
}

#[inline(always)]
fn gather_block<const B: usize, const SUM: bool, const CHECK: bool>(ring: &[f64], rows: &[(usize, f64)], lane: usize, out: &mut [f64], sums: &mut [f64]) -> bool {
    let (&(first, p), rest) = rows.split_first().expect("a row to gather");
    let row: &[f64; B] = ring[first + lane..first + lane + B].try_into().expect("B lanes");
    let mut sum = [0.0; B];
    for k in 0..B {
        sum[k] = row[k] * p;
    }
    for &(from, p) in rest {
        let row: &[f64; B] = ring[from + lane..from + lane + B].try_into().expect("B lanes");
        for k in 0..B {
            sum[k] += row[k] * p;
        }
    }
    out[lane..lane + B].copy_from_slice(&sum);
    let mut any = false;
    if SUM {
        let sums: &mut [f64; B] = (&mut sums[lane..lane + B]).try_into().expect("B lanes");
        for k in 0..B {
            sums[k] += sum[k];
            if CHECK {
                any |= sum[k] != 0.0;
            }
        }
    }
    any
}
