//! D* Lite (Koenig and Likhachev, 2002), the incremental version of the paper's Figure 3
//! with the `km` key modifier: it searches from the goal back toward the start, so when the
//! robot moves or edge costs change it repairs the costs it has instead of starting over.
//!
//! Generic over a [`Graph`] of directed edges with non-negative costs (infinite = no edge).
//! The caller changes costs in its graph, then tells the search which edges changed.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// A directed graph the search reads. Costs may change between calls; report each change
/// with [`DStarLite::edge_changed`].
pub trait Graph {
    fn node_count(&self) -> usize;
    /// Each successor `v` of `u` with the cost of `u -> v` (infinite = impassable).
    fn successors(&self, u: usize, out: &mut Vec<(usize, f64)>);
    /// Each predecessor `v` of `u` with the cost of `v -> u`.
    fn predecessors(&self, u: usize, out: &mut Vec<(usize, f64)>);
    /// A consistent lower bound on the cost from `a` to `b`.
    fn heuristic(&self, a: usize, b: usize) -> f64;
}

/// Keys this close (relative) to the start's count as ties, settled before the search stops.
const TIE_TOLERANCE: f64 = 1e-9;

#[derive(Debug, Clone, Copy, PartialEq)]
struct Key(f64, f64);

impl Eq for Key {}

impl Ord for Key {
    fn cmp(&self, o: &Self) -> Ordering {
        self.0.total_cmp(&o.0).then(self.1.total_cmp(&o.1))
    }
}

impl PartialOrd for Key {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

/// The search state of one goal.
#[derive(Debug, Clone)]
pub struct DStarLite {
    g: Vec<f64>,
    rhs: Vec<f64>,
    /// The key each node is queued under, if it is queued (the heap holds stale entries
    /// too; they are skipped when popped).
    queued: Vec<Option<Key>>,
    heap: BinaryHeap<std::cmp::Reverse<(Key, usize)>>,
    km: f64,
    start: usize,
    last: usize,
    goal: usize,
    scratch: Vec<(usize, f64)>,
    /// Nodes expanded since the search was created.
    pub expansions: u64,
}

impl DStarLite {
    /// A search from `start` to `goal` (nothing computed yet).
    pub fn new<G: Graph>(graph: &G, start: usize, goal: usize) -> Self {
        let n = graph.node_count();
        let mut s = Self {
            g: vec![f64::INFINITY; n],
            rhs: vec![f64::INFINITY; n],
            queued: vec![None; n],
            heap: BinaryHeap::new(),
            km: 0.0,
            start,
            last: start,
            goal,
            scratch: Vec::with_capacity(8),
            expansions: 0,
        };
        s.rhs[goal] = 0.0;
        let k = s.key(graph, goal);
        s.push(goal, k);
        s
    }

    pub fn start(&self) -> usize {
        self.start
    }

    pub fn goal(&self) -> usize {
        self.goal
    }

    /// The cost from `u` to the goal as far as the search knows (after [`compute`]).
    ///
    /// [`compute`]: Self::compute
    pub fn cost_to_goal(&self, u: usize) -> f64 {
        self.g[u]
    }

    fn key<G: Graph>(&self, graph: &G, s: usize) -> Key {
        let m = self.g[s].min(self.rhs[s]);
        Key(m + graph.heuristic(self.start, s) + self.km, m)
    }

    fn push(&mut self, u: usize, k: Key) {
        self.queued[u] = Some(k);
        self.heap.push(std::cmp::Reverse((k, u)));
    }

    /// The smallest live entry of the queue, dropping stale ones.
    fn top(&mut self) -> Option<(Key, usize)> {
        while let Some(&std::cmp::Reverse((k, u))) = self.heap.peek() {
            if self.queued[u] == Some(k) {
                return Some((k, u));
            }
            self.heap.pop();
        }
        None
    }

    fn update_vertex<G: Graph>(&mut self, graph: &G, u: usize) {
        if u != self.goal {
            let mut best = f64::INFINITY;
            let mut succ = std::mem::take(&mut self.scratch);
            succ.clear();
            graph.successors(u, &mut succ);
            for &(v, c) in &succ {
                best = best.min(c + self.g[v]);
            }
            self.scratch = succ;
            self.rhs[u] = best;
        }
        self.queued[u] = None;
        if self.g[u] != self.rhs[u] {
            let k = self.key(graph, u);
            self.push(u, k);
        }
    }

    /// The robot is now at `start`: later keys account for the move (`km`).
    pub fn move_start<G: Graph>(&mut self, graph: &G, start: usize) {
        if start != self.start {
            self.km += graph.heuristic(self.last, start);
            self.last = start;
            self.start = start;
        }
    }

    /// The cost of `u -> v` changed in the graph.
    pub fn edge_changed<G: Graph>(&mut self, graph: &G, u: usize, _v: usize) {
        self.update_vertex(graph, u);
    }

    /// Brings the costs up to date for the current start. Returns the nodes expanded.
    pub fn compute<G: Graph>(&mut self, graph: &G) -> u64 {
        let before = self.expansions;
        let mut preds = Vec::with_capacity(8);
        while let Some((k_old, u)) = self.top() {
            let k_start = self.key(graph, self.start);
            // The paper stops at `k_old >= k_start`. On a grid, where countless paths tie,
            // a node of the shortest path can round to a key a hair above the start's and
            // be left inconsistent, breaking the path; settle ties within a tolerance too.
            let tol = TIE_TOLERANCE * (1.0 + k_start.0.abs());
            if k_old.0 > k_start.0 + tol && self.rhs[self.start] == self.g[self.start] {
                break;
            }
            self.expansions += 1;
            let k_new = self.key(graph, u);
            if k_old < k_new {
                self.push(u, k_new);
            } else if self.g[u] > self.rhs[u] {
                self.g[u] = self.rhs[u];
                self.queued[u] = None;
                preds.clear();
                graph.predecessors(u, &mut preds);
                for &(p, _) in &preds {
                    self.update_vertex(graph, p);
                }
            } else {
                self.g[u] = f64::INFINITY;
                preds.clear();
                graph.predecessors(u, &mut preds);
                for &(p, _) in &preds {
                    self.update_vertex(graph, p);
                }
                self.update_vertex(graph, u);
            }
        }
        self.expansions - before
    }

    /// The path from the start to the goal by the computed costs (start and goal included),
    /// or `None` if the goal is unreachable.
    pub fn path<G: Graph>(&self, graph: &G) -> Option<Vec<usize>> {
        if !self.g[self.start].is_finite() {
            return None;
        }
        let mut path = vec![self.start];
        let mut u = self.start;
        let mut succ = Vec::with_capacity(8);
        while u != self.goal {
            succ.clear();
            graph.successors(u, &mut succ);
            let (next, cost) = succ
                .iter()
                .map(|&(v, c)| (v, c + self.g[v]))
                .min_by(|a, b| a.1.total_cmp(&b.1))?;
            if !cost.is_finite() || path.len() > self.g.len() {
                return None;
            }
            path.push(next);
            u = next;
        }
        Some(path)
    }
}

/// Plain Dijkstra from `start`: the reference the tests hold D* Lite to.
pub fn dijkstra<G: Graph>(graph: &G, start: usize, goal: usize) -> f64 {
    let n = graph.node_count();
    let mut dist = vec![f64::INFINITY; n];
    let mut heap = BinaryHeap::new();
    dist[start] = 0.0;
    heap.push(std::cmp::Reverse((Key(0.0, 0.0), start)));
    let mut succ = Vec::new();
    while let Some(std::cmp::Reverse((Key(d, _), u))) = heap.pop() {
        if d > dist[u] {
            continue;
        }
        if u == goal {
            return d;
        }
        succ.clear();
        graph.successors(u, &mut succ);
        for &(v, c) in &succ {
            let nd = d + c;
            if nd < dist[v] {
                dist[v] = nd;
                heap.push(std::cmp::Reverse((Key(nd, 0.0), v)));
            }
        }
    }
    dist[goal]
}
