//! Min-max team routing: the multi-agent open travelling-salesman problem whose cost is the
//! longest route (the team's time to visit every stop). Cheapest insertion under the min-max
//! key builds the routes; 2-opt inside each route, relocations and swaps of stops improve them.
//! The tour teacher (`planners::tour`) routes agents over viewpoints.

/// Improving local-search moves per routing, at most.
const MAX_MOVES: usize = 200;

/// Smallest gain, in distance units, that counts as an improvement (guards float cycles).
const MIN_GAIN: f32 = 1e-3;

/// Distances of a routing instance: from each agent's start to each stop, and between stops
/// (symmetric). `f32::INFINITY` marks a stop an agent cannot reach.
#[derive(Debug, Clone, Copy)]
pub struct Distances<'a> {
    /// `from_start[agent][stop]`.
    pub from_start: &'a [Vec<f32>],
    /// `between[stop][stop]`.
    pub between: &'a [Vec<f32>],
}

impl Distances<'_> {
    fn agents(&self) -> usize {
        self.from_start.len()
    }

    fn stops(&self) -> usize {
        self.between.len()
    }

    /// Distance from the node before position `pos` of `route` (the start at 0) to `stop`.
    fn leg_to(&self, agent: usize, route: &[usize], pos: usize, stop: usize) -> f32 {
        match pos.checked_sub(1) {
            None => self.from_start[agent][stop],
            Some(p) => self.between[route[p]][stop],
        }
    }

    /// Length of an open route from the agent's start through its stops in order.
    pub fn route_length(&self, agent: usize, route: &[usize]) -> f32 {
        let Some(&first) = route.first() else { return 0.0 };
        self.from_start[agent][first] + route.windows(2).map(|w| self.between[w[0]][w[1]]).sum::<f32>()
    }

    /// Added length of inserting `stop` at position `pos` of `agent`'s route.
    fn insertion_delta(&self, agent: usize, route: &[usize], pos: usize, stop: usize) -> f32 {
        self.detour(agent, route, pos, stop, route.get(pos).copied())
    }

    /// Length saved by removing position `pos` of `agent`'s route.
    fn removal_gain(&self, agent: usize, route: &[usize], pos: usize) -> f32 {
        self.detour(agent, route, pos, route[pos], route.get(pos + 1).copied())
    }

    /// What passing through `stop` between the node before position `pos` and `next` (none at
    /// a route's end) adds over going straight there.
    fn detour(&self, agent: usize, route: &[usize], pos: usize, stop: usize, next: Option<usize>) -> f32 {
        let before = self.leg_to(agent, route, pos, stop);
        match next {
            None => before,
            Some(next) => before + self.between[stop][next] - self.leg_to(agent, route, pos, next),
        }
    }
}

/// Each agent's stops in visiting order, every stop reachable by some agent on exactly one
/// route; stops no agent reaches are left out. Deterministic for given distances.
pub fn min_max_routes(d: Distances<'_>) -> Vec<Vec<usize>> {
    let mut routes = insert_cheapest(d);
    for (agent, route) in routes.iter_mut().enumerate() {
        two_opt(d, agent, route);
    }
    for _ in 0..MAX_MOVES {
        if !improve_once(d, &mut routes) {
            break;
        }
    }
    routes
}

/// The longest route's length.
pub fn makespan(d: Distances<'_>, routes: &[Vec<usize>]) -> f32 {
    routes.iter().enumerate().map(|(a, r)| d.route_length(a, r)).fold(0.0, f32::max)
}

/// Cheapest insertion: each step inserts the (stop, agent, position) whose resulting makespan
/// is smallest, then whose added length is.
fn insert_cheapest(d: Distances<'_>) -> Vec<Vec<usize>> {
    let n = d.agents();
    let mut routes: Vec<Vec<usize>> = vec![Vec::new(); n];
    let mut lengths = vec![0.0f32; n];
    let mut left: Vec<usize> = (0..d.stops()).filter(|&s| (0..n).any(|a| d.from_start[a][s].is_finite())).collect();
    while !left.is_empty() {
        let span = lengths.iter().copied().fold(0.0, f32::max);
        let mut best: Option<((f32, f32), usize, usize, usize)> = None;
        for (li, &stop) in left.iter().enumerate() {
            for agent in 0..n {
                for pos in 0..=routes[agent].len() {
                    let delta = d.insertion_delta(agent, &routes[agent], pos, stop);
                    if !delta.is_finite() {
                        continue;
                    }
                    let key = (span.max(lengths[agent] + delta), delta);
                    if best.is_none_or(|(k, ..)| key < k) {
                        best = Some((key, li, agent, pos));
                    }
                }
            }
        }
        let Some(((_, delta), li, agent, pos)) = best else { break };
        routes[agent].insert(pos, left.swap_remove(li));
        lengths[agent] += delta;
    }
    routes
}

/// 2-opt on one open route with its start fixed: reverses segments while that shortens it.
fn two_opt(d: Distances<'_>, agent: usize, route: &mut [usize]) {
    let k = route.len();
    let mut improved = true;
    while improved {
        improved = false;
        for i in 0..k {
            for j in i + 1..k {
                let before_i = d.leg_to(agent, route, i, route[i]);
                let after_i = d.leg_to(agent, route, i, route[j]);
                let (old_tail, new_tail) = match route.get(j + 1) {
                    None => (0.0, 0.0),
                    Some(&next) => (d.between[route[j]][next], d.between[route[i]][next]),
                };
                if after_i + new_tail + MIN_GAIN < before_i + old_tail {
                    route[i..=j].reverse();
                    improved = true;
                }
            }
        }
    }
}

/// A local-search move on the routes.
#[derive(Debug, Clone, Copy)]
enum Move {
    /// Stop `from` of `route` to position `pos` of route `to` (which may be `route`).
    Relocate { route: usize, from: usize, to: usize, pos: usize },
    /// Stop `from` of `route` and stop `with` of route `to` change places.
    Swap { route: usize, from: usize, to: usize, with: usize },
}

/// Applies the best move (a relocation of one stop, within its route or into another, or a swap
/// of two routes' stops) under the key (makespan, total length); false when no move improves
/// the key. The total breaks the plateaus of a pure min-max objective: shortening a route that
/// is not the longest frees it to take stops later.
fn improve_once(d: Distances<'_>, routes: &mut [Vec<usize>]) -> bool {
    let n = routes.len();
    let lengths: Vec<f32> = (0..n).map(|a| d.route_length(a, &routes[a])).collect();
    let total: f32 = lengths.iter().sum();
    let span = lengths.iter().copied().fold(0.0, f32::max);
    // The makespan and total once routes `a` and `b` have the new lengths `la` and `lb`.
    let key = |a: usize, la: f32, b: usize, lb: f32| {
        let others = (0..n).filter(|&r| r != a && r != b).map(|r| lengths[r]).fold(0.0, f32::max);
        let total = total - lengths[a] + la - if a == b { 0.0 } else { lengths[b] - lb };
        (others.max(la).max(lb), total)
    };
    let better = |k: (f32, f32), than: (f32, f32)| k.0 + MIN_GAIN < than.0 || (k.0 <= than.0 + MIN_GAIN * 0.5 && k.1 + MIN_GAIN < than.1);
    let mut best: Option<((f32, f32), Move)> = None;
    // Scratch routes for the trial moves, refilled in place (no allocation per candidate).
    let (mut trial, mut mine, mut theirs) = (Vec::new(), Vec::new(), Vec::new());
    for a in 0..n {
        for from in 0..routes[a].len() {
            let stop = routes[a][from];
            let shortened = lengths[a] - d.removal_gain(a, &routes[a], from);
            trial.clone_from(&routes[a]);
            trial.remove(from);
            for pos in 0..=trial.len() {
                let moved = shortened + d.insertion_delta(a, &trial, pos, stop);
                let k = key(a, moved, a, moved);
                if better(k, (span, total)) && best.is_none_or(|(b, _)| better(k, b)) {
                    best = Some((k, Move::Relocate { route: a, from, to: a, pos }));
                }
            }
            for b in (0..n).filter(|&b| b != a) {
                for pos in 0..=routes[b].len() {
                    let grown = lengths[b] + d.insertion_delta(b, &routes[b], pos, stop);
                    let k = key(a, shortened, b, grown);
                    if better(k, (span, total)) && best.is_none_or(|(bk, _)| better(k, bk)) {
                        best = Some((k, Move::Relocate { route: a, from, to: b, pos }));
                    }
                }
                if b < a {
                    continue;
                }
                for with in 0..routes[b].len() {
                    mine.clone_from(&routes[a]);
                    theirs.clone_from(&routes[b]);
                    std::mem::swap(&mut mine[from], &mut theirs[with]);
                    let k = key(a, d.route_length(a, &mine), b, d.route_length(b, &theirs));
                    if better(k, (span, total)) && best.is_none_or(|(bk, _)| better(k, bk)) {
                        best = Some((k, Move::Swap { route: a, from, to: b, with }));
                    }
                }
            }
        }
    }
    let Some((_, m)) = best else { return false };
    let (a, b) = match m {
        Move::Relocate { route, from, to, pos } => {
            let stop = routes[route].remove(from);
            routes[to].insert(pos, stop);
            (route, to)
        }
        Move::Swap { route, from, to, with } => {
            let stop = routes[route][from];
            routes[route][from] = routes[to][with];
            routes[to][with] = stop;
            (route, to)
        }
    };
    two_opt(d, a, &mut routes[a]);
    two_opt(d, b, &mut routes[b]);
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn euclid(a: (f32, f32), b: (f32, f32)) -> f32 {
        (a.0 - b.0).hypot(a.1 - b.1)
    }

    fn instance(starts: &[(f32, f32)], stops: &[(f32, f32)]) -> (Vec<Vec<f32>>, Vec<Vec<f32>>) {
        let from_start = starts.iter().map(|&s| stops.iter().map(|&p| euclid(s, p)).collect()).collect();
        let between = stops.iter().map(|&a| stops.iter().map(|&b| euclid(a, b)).collect()).collect();
        (from_start, between)
    }

    /// The best makespan over every assignment and order (tiny instances only).
    fn brute_force(d: Distances<'_>) -> f32 {
        fn go(d: Distances<'_>, left: &mut Vec<usize>, routes: &mut Vec<Vec<usize>>, best: &mut f32) {
            let span = makespan(d, routes);
            if span >= *best {
                return;
            }
            let Some(stop) = left.pop() else {
                *best = span;
                return;
            };
            for a in 0..routes.len() {
                for pos in 0..=routes[a].len() {
                    routes[a].insert(pos, stop);
                    go(d, left, routes, best);
                    routes[a].remove(pos);
                }
            }
            left.push(stop);
        }
        let mut best = f32::INFINITY;
        go(d, &mut (0..d.stops()).collect(), &mut vec![Vec::new(); d.agents()], &mut best);
        best
    }

    #[test]
    fn every_reachable_stop_is_on_exactly_one_route() {
        let starts = [(0.0, 0.0), (10.0, 0.0), (5.0, 5.0)];
        let stops: Vec<(f32, f32)> = (0..30).map(|i| ((i * 7 % 13) as f32, (i * 5 % 11) as f32)).collect();
        let (mut from_start, between) = instance(&starts, &stops);
        for row in &mut from_start {
            row[4] = f32::INFINITY;
        }
        let routes = min_max_routes(Distances { from_start: &from_start, between: &between });
        let mut seen: Vec<usize> = routes.concat();
        seen.sort_unstable();
        let expected: Vec<usize> = (0..30).filter(|&s| s != 4).collect();
        assert_eq!(seen, expected);
    }

    #[test]
    fn two_agents_at_the_ends_of_a_corridor_split_it_between_them() {
        let starts = [(0.0, 0.0), (20.0, 0.0)];
        let stops: Vec<(f32, f32)> = (1..20).map(|x| (x as f32, 0.0)).collect();
        let (from_start, between) = instance(&starts, &stops);
        let d = Distances { from_start: &from_start, between: &between };
        let routes = min_max_routes(d);
        // The optimum: each walks to the middle, 10 (one of them 9).
        assert!((makespan(d, &routes) - 10.0).abs() < 1e-4, "makespan {}", makespan(d, &routes));
    }

    #[test]
    fn routes_come_close_to_the_optimum_on_small_random_instances() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut ratios = Vec::new();
        for _ in 0..40 {
            let mut point = || (rng.random_range(0.0..10.0f32), rng.random_range(0.0..10.0f32));
            let starts = [point(), point()];
            let stops: Vec<(f32, f32)> = (0..6).map(|_| point()).collect();
            let (from_start, between) = instance(&starts, &stops);
            let d = Distances { from_start: &from_start, between: &between };
            let routes = min_max_routes(d);
            ratios.push(makespan(d, &routes) / brute_force(d));
        }
        let worst = ratios.iter().copied().fold(0.0, f32::max);
        let mean = ratios.iter().sum::<f32>() / ratios.len() as f32;
        assert!(ratios.iter().all(|&r| r >= 1.0 - 1e-4), "a heuristic beat the optimum: {ratios:?}");
        assert!(mean < 1.05 && worst < 1.35, "mean ratio {mean:.3}, worst {worst:.3}");
    }
}
