//! The planner's tree: 32-byte vertices and the append-only prefix sums of their weights.
//!
//! Drawing a vertex with probability proportional to its weight is a search for the first
//! prefix sum above a uniform `u`. [`PrefixSums`] keeps, besides the prefix sum of every
//! vertex, four coarser levels: each holds the entry at the end of every block of [`BLOCK`]
//! entries of the level below. A draw is a binary search of the small top level (one entry
//! per 4 096 vertices: under 500 for the paper's two million), then, level by level, a count
//! of the entries ≤ `u` in one block. A block is one cache line, and a count over it is
//! branch-free; in a sorted array the count is exactly the binary search's partition point,
//! so the draw is the same vertex a plain search of the whole array would give. The planner
//! runs the levels as passes over all of an iteration's draws, prefetching each draw's next
//! line, so the cache misses of the draws overlap.

/// One tree vertex: 32 bytes, so fetching a drawn vertex touches one cache line.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(32))]
pub(crate) struct Vertex {
    pub x: f32,
    pub y: f32,
    pub z: f32,
    pub cx: f32,
    pub sy: f32,
    pub bank: f32,
    pub cost: f32,
    pub parent: u32,
}

/// Asks the kernel to back `v`'s buffer with 2 MiB pages where it can. The planner draws
/// vertices at random from a tree of tens of megabytes: with 4 KiB pages nearly every draw
/// also misses the TLB, and the page walk costs more than the cache miss itself. Only affects
/// pages not yet touched, so call it right after reserving.
fn advise_huge_pages<T>(v: &Vec<T>) {
    #[cfg(target_os = "linux")]
    {
        const HUGE: usize = 2 << 20;
        let start = v.as_ptr() as usize;
        let lo = start.next_multiple_of(HUGE);
        let hi = (start + v.capacity() * size_of::<T>()) / HUGE * HUGE;
        if hi > lo {
            // SAFETY: the range lies inside `v`'s allocation; MADV_HUGEPAGE only changes how
            // the kernel backs it, never its contents. A refusal (no THP) is harmless.
            unsafe {
                libc::madvise(lo as *mut libc::c_void, hi - lo, libc::MADV_HUGEPAGE);
            }
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = v;
}

/// Makes room for `n` elements in `v` (kept from call to call), backed by 2 MiB pages when the
/// buffer is new.
pub(crate) fn reserve_huge<T>(v: &mut Vec<T>, n: usize) {
    if v.capacity() < v.len() + n {
        v.reserve(n);
        advise_huge_pages(v);
    }
}

/// Starts loading the cache line at `p`, for writing if `WRITE` (any address: a prefetch
/// never faults). Appends to a tree of tens of megabytes write memory that is no longer
/// cached; fetching each line a little ahead of the end as the tree grows spreads those misses
/// out, where one burst per iteration would fill the core's miss buffers and stall.
#[inline(always)]
pub(crate) fn prefetch<const WRITE: bool, T>(p: *const T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch never faults, whatever the address.
    unsafe {
        use std::arch::x86_64::{_MM_HINT_ET0, _MM_HINT_T0, _mm_prefetch};
        if WRITE {
            _mm_prefetch::<_MM_HINT_ET0>(p as *const i8);
        } else {
            _mm_prefetch::<_MM_HINT_T0>(p as *const i8);
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}

/// Entries per block of each level of [`PrefixSums`]: one 64-byte cache line of f64.
pub(crate) const BLOCK: usize = 8;

/// Levels of [`PrefixSums`]: the prefix sums themselves and four coarser ones; the top level
/// holds one entry per 8⁴ = 4 096 vertices (under 500 for the paper's two million).
const LEVELS: usize = 5;

/// One level: its entries start at `buf[off]`, on a cache-line boundary, so every block is one
/// line.
#[derive(Default)]
struct Level {
    buf: Vec<f64>,
    off: usize,
}

impl Level {
    /// Empties the level, keeping room for `n` entries.
    fn reset(&mut self, n: usize) {
        self.buf.clear();
        reserve_huge(&mut self.buf, n + BLOCK);
        // Entries (8-byte aligned) start at the next 64-byte boundary; pushes never move the
        // buffer, as the capacity is the most a plan appends.
        self.off = (self.buf.as_ptr() as usize).wrapping_neg() % 64 / size_of::<f64>();
        self.buf.resize(self.off, 0.0);
    }

    #[inline(always)]
    fn entries(&self) -> &[f64] {
        &self.buf[self.off..]
    }

    #[inline(always)]
    fn len(&self) -> usize {
        self.buf.len() - self.off
    }
}

/// Append-only prefix sums of vertex weights with coarser levels over them (see the module
/// docs).
pub(crate) struct PrefixSums {
    /// `levels[0]` holds the prefix sum at every vertex; `levels[j]` the entry at the end of
    /// every full block of `levels[j − 1]`.
    levels: [Level; LEVELS],
    total: f64,
}

impl PrefixSums {
    /// Empty sums.
    pub fn new() -> Self {
        PrefixSums {
            levels: Default::default(),
            total: 0.0,
        }
    }

    /// Empties the sums, keeping room for `n` vertices.
    pub fn reset(&mut self, n: usize) {
        let mut n = n;
        for level in &mut self.levels {
            level.reset(n);
            n = n / BLOCK + 1;
        }
        self.total = 0.0;
    }

    /// Records a completed block of level `j − 1` ending at `value` in level `j` and above.
    #[inline(always)]
    fn close_block(&mut self, value: f64) {
        for level in &mut self.levels[1..] {
            level.buf.push(value);
            if !level.len().is_multiple_of(BLOCK) {
                break;
            }
        }
    }

    /// Appends a vertex of weight `w` (≥ 0).
    #[inline(always)]
    pub fn push(&mut self, w: f64) {
        self.extend(std::iter::once(w));
    }

    /// Appends vertices of weights `ws` (each ≥ 0): the same sums as pushing them one by one.
    #[inline(always)]
    pub fn extend(&mut self, ws: impl ExactSizeIterator<Item = f64>) {
        let fine = &mut self.levels[0].buf;
        let start = fine.len();
        fine.reserve(ws.len());
        let mut total = self.total;
        let mut written = 0;
        for (slot, w) in fine.spare_capacity_mut().iter_mut().zip(ws) {
            total += w;
            slot.write(total);
            written += 1;
        }
        // SAFETY: the loop initialised the first `written` spare slots.
        unsafe { fine.set_len(start + written) };
        self.total = total;
        // The ends of the blocks just completed.
        let off = self.levels[0].off;
        let (first, len) = (start - off, self.levels[0].len());
        let mut end = (first / BLOCK + 1) * BLOCK;
        while end <= len {
            let value = self.levels[0].buf[off + end - 1];
            self.close_block(value);
            end += BLOCK;
        }
    }

    /// [`prefetch`] for writing of the line of prefix sum `i`.
    #[inline(always)]
    pub fn prefetch_write(&self, i: usize) {
        let fine = &self.levels[0];
        prefetch::<true, _>(fine.buf.as_ptr().wrapping_add(fine.off + i));
    }

    /// Sum of all weights.
    #[inline(always)]
    pub fn total(&self) -> f64 {
        self.total
    }

    /// Number of levels a draw descends through after [`PrefixSums::find_top`]: a draw is
    /// `find_top`, then [`PrefixSums::find_down`] for levels `DEPTH − 1` down to 0.
    pub const DEPTH: usize = LEVELS - 1;

    /// A draw's first step: the block of level `DEPTH − 1` that holds `u` (a binary search of
    /// the small top level), with that block's line prefetched.
    #[inline(always)]
    pub fn find_top(&self, u: f64) -> usize {
        let b = self.levels[LEVELS - 1]
            .entries()
            .partition_point(|&c| c <= u);
        self.prefetch_block(LEVELS - 2, b);
        b
    }

    /// A draw's step down to level `j`: from the block `b` of level `j` that holds `u`, the
    /// block of level `j − 1` that does (prefetched), or for `j = 0` the vertex itself: the
    /// first whose prefix sum exceeds `u`, the last if none does.
    #[inline(always)]
    pub fn find_down(&self, j: usize, b: usize, u: f64) -> usize {
        let i = count_le(self.levels[j].entries(), b * BLOCK, u);
        if j > 0 {
            self.prefetch_block(j - 1, i);
            i
        } else {
            i.min(self.levels[0].len().saturating_sub(1))
        }
    }

    #[inline(always)]
    fn prefetch_block(&self, j: usize, b: usize) {
        let level = &self.levels[j];
        prefetch::<false, _>(level.buf.as_ptr().wrapping_add(level.off + b * BLOCK));
    }

    /// The first vertex whose prefix sum exceeds `u` (the last vertex if none does): the
    /// partition point of the prefix sums for `c <= u`, clamped to the last index. The planner
    /// runs the same steps interleaved over a whole iteration's draws.
    #[cfg(test)]
    fn find(&self, u: f64) -> usize {
        let mut b = self.find_top(u);
        for j in (0..Self::DEPTH).rev() {
            b = self.find_down(j, b, u);
        }
        b
    }
}

/// `lo` plus the number of entries ≤ `u` in the block of the sorted `v` that starts at `lo`:
/// the partition point of `v` for `c <= u`, given that every entry before `lo` is ≤ `u` and
/// the entry at `lo + BLOCK − 1` (if any) is not.
#[inline(always)]
fn count_le(v: &[f64], lo: usize, u: f64) -> usize {
    match v.get(lo..lo + BLOCK) {
        Some(block) => {
            let block: &[f64; BLOCK] = block.try_into().expect("a full block");
            lo + block.iter().map(|&c| (c <= u) as usize).sum::<usize>()
        }
        None => lo + v.get(lo..).unwrap_or(&[]).partition_point(|&c| c <= u),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    /// The reference: a binary search of the whole array.
    fn reference(fine: &[f64], u: f64) -> usize {
        fine.partition_point(|&c| c <= u).min(fine.len() - 1)
    }

    #[test]
    fn find_is_the_partition_point_of_the_whole_array() {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(3);
        // Sizes around the block ends of every level, weights with zeros and ties.
        let mut sizes = vec![1usize, 2, 300_000];
        for k in 1..=5 {
            let b = BLOCK.pow(k);
            sizes.extend([b - 1, b, b + 1]);
        }
        for n in sizes {
            let weights: Vec<f64> = (0..n)
                .map(|i| match i % 7 {
                    0 => 0.0,
                    1 => 1e-30,
                    _ => rng.random::<f64>(),
                })
                .collect();
            // One by one, and in runs of 0 to 24 (the planner's appends).
            let mut s = PrefixSums::new();
            s.reset(n);
            for &w in &weights {
                s.push(w);
            }
            let mut runs = PrefixSums::new();
            runs.reset(n);
            let mut i = 0;
            while i < n {
                let k = rng.random_range(0..25).min(n - i);
                runs.extend(weights[i..i + k].iter().copied());
                i += k;
            }
            for (a, b) in s.levels.iter().zip(&runs.levels) {
                assert_eq!(a.entries(), b.entries(), "n {n}");
            }
            assert_eq!(s.total(), runs.total());
            let fine = s.levels[0].entries().to_vec();
            assert_eq!(fine.len(), n);
            let total = s.total();
            let mut us: Vec<f64> = (0..2000).map(|_| rng.random::<f64>() * total).collect();
            // Exactly every prefix sum, and the ends.
            us.extend(fine.iter().step_by(97).copied());
            us.extend([0.0, total, total * 2.0, -1.0]);
            for u in us {
                assert_eq!(s.find(u), reference(&fine, u), "n {n}, u {u}");
            }
        }
    }
}
