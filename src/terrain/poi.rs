//! Pole of Inaccessibility (PAPER §4, Algorithm 1): the grass point farthest from anything
//! that is not grass, i.e. the centre of the largest all-grass square inside the map.
//!
//! [`pole_of_inaccessibility`] is the O(n) maximal-square dynamic programme;
//! [`pole_brute_force`] grows a square at every cell and exists to check it. Both break ties
//! the same way: the largest square whose bottom-right corner comes first in row-major order.
//!
//! Both take an optional label per cell: with labels, a square must also lie inside one label
//! (one Voronoi field), so the pole is the centre of the largest square *inside one grass
//! field* and the target field is then that field. Without labels it is the paper's literal
//! definition over the whole grass mask.

/// The largest all-grass square.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Poi {
    /// Side of the square, tiles.
    pub side: u32,
    /// Column of its top-left tile.
    pub x0: u32,
    /// Row of its top-left tile.
    pub y0: u32,
}

impl Poi {
    /// Centre of the square in tile units (may be a tile corner for even sides).
    pub fn centre_tiles(&self) -> (f32, f32) {
        (
            self.x0 as f32 + self.side as f32 * 0.5,
            self.y0 as f32 + self.side as f32 * 0.5,
        )
    }
}

/// The largest all-`true` square of a row-major `w × h` mask, in O(w·h). `None` if the mask
/// has no `true` cell.
pub fn pole_of_inaccessibility(
    mask: &[bool],
    labels: Option<&[u32]>,
    w: usize,
    h: usize,
) -> Option<Poi> {
    assert_eq!(mask.len(), w * h, "mask size");
    let same = |a: usize, b: usize| labels.is_none_or(|l| l[a] == l[b]);
    let mut prev = vec![0u32; w];
    let mut cur = vec![0u32; w];
    let mut best: Option<(u32, usize, usize)> = None;
    for y in 0..h {
        for x in 0..w {
            cur[x] = if mask[y * w + x] {
                let i = y * w + x;
                if x == 0 || y == 0 {
                    1
                } else {
                    let up = if same(i, i - w) { prev[x] } else { 0 };
                    let left = if same(i, i - 1) { cur[x - 1] } else { 0 };
                    let diag = if same(i, i - w - 1) { prev[x - 1] } else { 0 };
                    1 + up.min(left).min(diag)
                }
            } else {
                0
            };
            if cur[x] > best.map_or(0, |b| b.0) {
                best = Some((cur[x], x, y));
            }
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    best.map(|(s, x, y)| Poi {
        side: s,
        x0: (x + 1 - s as usize) as u32,
        y0: (y + 1 - s as usize) as u32,
    })
}

/// Per label: the largest all-`true` square inside that label (ties broken as in
/// [`pole_of_inaccessibility`]), ordered by label. One O(w·h) pass.
pub fn poles_per_label(mask: &[bool], labels: &[u32], w: usize, h: usize) -> Vec<(u32, Poi)> {
    assert_eq!(mask.len(), w * h, "mask size");
    assert_eq!(labels.len(), w * h, "labels size");
    let mut prev = vec![0u32; w];
    let mut cur = vec![0u32; w];
    let mut best: std::collections::BTreeMap<u32, (u32, usize, usize)> = Default::default();
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            cur[x] = if mask[i] {
                if x == 0 || y == 0 {
                    1
                } else {
                    let l = labels[i];
                    let up = if labels[i - w] == l { prev[x] } else { 0 };
                    let left = if labels[i - 1] == l { cur[x - 1] } else { 0 };
                    let diag = if labels[i - w - 1] == l {
                        prev[x - 1]
                    } else {
                        0
                    };
                    1 + up.min(left).min(diag)
                }
            } else {
                0
            };
            if cur[x] > 0 {
                let b = best.entry(labels[i]).or_insert((0, x, y));
                if cur[x] > b.0 {
                    *b = (cur[x], x, y);
                }
            }
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    best.into_iter()
        .map(|(l, (s, x, y))| {
            (
                l,
                Poi {
                    side: s,
                    x0: (x + 1 - s as usize) as u32,
                    y0: (y + 1 - s as usize) as u32,
                },
            )
        })
        .collect()
}

/// Brute force: for every bottom-right corner (row-major), grow the square while it stays
/// all-`true`. O(n · s³); for tests on small maps.
pub fn pole_brute_force(mask: &[bool], labels: Option<&[u32]>, w: usize, h: usize) -> Option<Poi> {
    let mut best: Option<Poi> = None;
    for y in 0..h {
        for x in 0..w {
            let mut s = 0usize;
            'grow: loop {
                let k = s + 1;
                if k > x + 1 || k > y + 1 {
                    break;
                }
                for yy in (y + 1 - k)..=y {
                    for xx in (x + 1 - k)..=x {
                        let same = labels.is_none_or(|l| l[yy * w + xx] == l[y * w + x]);
                        if !mask[yy * w + xx] || !same {
                            break 'grow;
                        }
                    }
                }
                s = k;
            }
            if s > 0 && s as u32 > best.map_or(0, |b| b.side) {
                best = Some(Poi {
                    side: s as u32,
                    x0: (x + 1 - s) as u32,
                    y0: (y + 1 - s) as u32,
                });
            }
        }
    }
    best
}
