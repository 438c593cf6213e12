//! A static kd-tree for exact nearest-neighbour queries that can start from a bound.
//!
//! ICP asks, iteration after iteration, for the nearest target point of source points that
//! moved a little since the last iteration. The distance to the last iteration's neighbour is
//! an upper bound on the new nearest distance; a search that starts from it prunes most of the
//! tree at once. General-purpose kd-trees (kiddo, nanoflann, Open3D's FLANN) start every query
//! from an infinite radius. This tree keeps its points in leaf order (buckets of at most
//! [`LEAF_SIZE`] contiguous points), splits at the median of the widest axis, and answers
//! [`KdTree::nearest`] exactly: the result is the nearest point, whatever the bound's source.

/// Points per leaf bucket, at most.
pub const LEAF_SIZE: usize = 8;

#[derive(Debug, Clone, Copy)]
enum Node {
    /// Points `start..end` of the tree order.
    Leaf { start: u32, end: u32 },
    /// Points with `p[dim] < value` are under `left`, the others under `right` (points equal to
    /// `value` may lie on either side; the search visits both when it has to).
    Split {
        dim: u8,
        value: f64,
        left: u32,
        right: u32,
    },
}

/// A kd-tree over 3-d points (finite coordinates).
#[derive(Debug, Clone)]
pub struct KdTree {
    points: Vec<[f64; 3]>,
    nodes: Vec<Node>,
}

#[inline]
fn dist2(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let (x, y, z) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    x * x + y * y + z * z
}

impl KdTree {
    /// Builds the tree over `points` (copied and reordered; at least one point).
    pub fn new(points: &[[f64; 3]]) -> Self {
        let mut tree = Self {
            points: points.to_vec(),
            nodes: Vec::with_capacity(2 * points.len() / LEAF_SIZE + 1),
        };
        if !points.is_empty() {
            tree.build(0, points.len());
        }
        tree
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether the tree holds no point.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Point `i` in the tree's order (the order of [`KdTree::nearest`]'s indices).
    pub fn point(&self, i: usize) -> [f64; 3] {
        self.points[i]
    }

    fn build(&mut self, lo: usize, hi: usize) -> u32 {
        let id = self.nodes.len() as u32;
        if hi - lo <= LEAF_SIZE {
            self.nodes.push(Node::Leaf {
                start: lo as u32,
                end: hi as u32,
            });
            return id;
        }
        let mut min = [f64::INFINITY; 3];
        let mut max = [f64::NEG_INFINITY; 3];
        for p in &self.points[lo..hi] {
            for d in 0..3 {
                min[d] = min[d].min(p[d]);
                max[d] = max[d].max(p[d]);
            }
        }
        let dim = (0..3)
            .max_by(|&a, &b| (max[a] - min[a]).total_cmp(&(max[b] - min[b])))
            .unwrap_or(0);
        let mid = lo + (hi - lo) / 2;
        self.points[lo..hi].select_nth_unstable_by(mid - lo, |a, b| a[dim].total_cmp(&b[dim]));
        let value = self.points[mid][dim];
        // Placeholder until both children exist.
        self.nodes.push(Node::Leaf { start: 0, end: 0 });
        let left = self.build(lo, mid);
        let right = self.build(mid, hi);
        self.nodes[id as usize] = Node::Split {
            dim: dim as u8,
            value,
            left,
            right,
        };
        id
    }

    /// The nearest point to `q` (squared distance and index in the tree's order), searching
    /// only for points strictly closer than `bound = (d2, i)`: `i` is returned when none is
    /// (`None` when `i` is `u32::MAX`). With `d2` the squared distance of `q` to point `i`,
    /// the result is the nearest point (that one or a nearer one).
    pub fn nearest(&self, q: &[f64; 3], bound: Option<(f64, u32)>) -> Option<(f64, u32)> {
        if self.nodes.is_empty() {
            return None;
        }
        let mut best = bound.unwrap_or((f64::INFINITY, u32::MAX));
        // Explicit stack of far sides still to visit: (node, the squared distance from q to
        // the node's cell as the splits above it bound it, the per-axis offsets behind that
        // distance). The cell distance grows as the search crosses splits on different axes,
        // which prunes far more than the distance to the last split alone.
        let mut stack = [(0u32, 0.0f64, [0.0f64; 3]); 64];
        let mut top = 1usize;
        while top > 0 {
            top -= 1;
            let (node, cell2, off) = stack[top];
            if cell2 >= best.0 {
                continue;
            }
            let mut at = node;
            let rd = cell2;
            loop {
                match self.nodes[at as usize] {
                    Node::Leaf { start, end } => {
                        for i in start..end {
                            let d2 = dist2(&self.points[i as usize], q);
                            if d2 < best.0 {
                                best = (d2, i);
                            }
                        }
                        break;
                    }
                    Node::Split {
                        dim,
                        value,
                        left,
                        right,
                    } => {
                        let d = dim as usize;
                        let diff = q[d] - value;
                        let (near, far) = if diff < 0.0 {
                            (left, right)
                        } else {
                            (right, left)
                        };
                        let far2 = rd - off[d] * off[d] + diff * diff;
                        if far2 < best.0 {
                            let mut far_off = off;
                            far_off[d] = diff;
                            if top < stack.len() {
                                stack[top] = (far, far2, far_off);
                                top += 1;
                            } else if let Some(b) = self.nearest(q, Some(best)) {
                                // Deeper than the stack (never for a median-split tree of
                                // fewer than 2^60 points): search from the root with the
                                // best so far.
                                best = b;
                            }
                        }
                        // The near side's cell is as far as this node's.
                        at = near;
                    }
                }
            }
        }
        (best.1 != u32::MAX).then_some(best)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn brute(points: &[[f64; 3]], q: &[f64; 3]) -> f64 {
        points
            .iter()
            .map(|p| dist2(p, q))
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn nearest_is_exact_with_and_without_a_bound() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for n in [1usize, 2, 7, 8, 9, 100, 2000] {
            let points: Vec<[f64; 3]> = (0..n)
                .map(|_| std::array::from_fn(|_| rng.random_range(-0.05..0.05)))
                .collect();
            let tree = KdTree::new(&points);
            for _ in 0..200 {
                let q: [f64; 3] = std::array::from_fn(|_| rng.random_range(-0.08..0.08));
                let truth = brute(&points, &q);
                let (d2, i) = tree.nearest(&q, None).unwrap();
                assert_eq!(d2, truth);
                assert_eq!(dist2(&tree.point(i as usize), &q), d2);
                // Any point's distance is a valid bound.
                let j = rng.random_range(0..n) as u32;
                let bound = (dist2(&tree.point(j as usize), &q), j);
                let (d2b, _) = tree.nearest(&q, Some(bound)).unwrap();
                assert_eq!(d2b, truth);
            }
        }
    }

    #[test]
    fn a_bound_below_every_point_finds_nothing_and_duplicates_are_fine() {
        let points = vec![[0.0, 0.0, 0.0]; 20];
        let tree = KdTree::new(&points);
        assert!(
            tree.nearest(&[1.0, 0.0, 0.0], Some((0.5, u32::MAX)))
                .is_none()
        );
        assert_eq!(tree.nearest(&[1.0, 0.0, 0.0], None).unwrap().0, 1.0);
        assert!(KdTree::new(&[]).nearest(&[0.0; 3], None).is_none());
    }
}
