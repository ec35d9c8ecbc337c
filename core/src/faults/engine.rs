//! The fault engine: what happens to one message on one directed link, drawn from the plan's
//! seeded generator. No I/O and no clock: the caller says the sim time (lockstep) or the fleet
//! time (realtime) and gets a [`Verdict`].
//!
//! Reproducibility: every link j -> i has its own ChaCha8 stream, seeded with the plan's seed
//! and selected by (j, i), so the draws of a link depend only on the seed and on the messages
//! of that link, in their order, not on the order links are served or on other links.
//! Every active fault of a link draws once per message (partition draws nothing), in plan
//! order, whatever the other faults decided.

use super::plan::{Channel, ChaosPlan, Effect, Fault, Jitter};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// What to do with one message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Verdict {
    /// Copies to deliver: 0 (dropped), 1, or 2 (duplicated).
    pub copies: u8,
    /// Delay of the delivery (s, >= 0; sim time in lockstep, wall time in realtime).
    pub delay_s: f64,
    /// Held back on purpose so later messages overtake it.
    pub reordered: bool,
}

impl Verdict {
    /// Delivered at once, once.
    pub const PASS: Self = Self { copies: 1, delay_s: 0.0, reordered: false };
}

#[derive(Debug, Clone)]
struct Link {
    rng: ChaCha8Rng,
    /// Gilbert-Elliott state per fault index (true = bad).
    bad: Vec<bool>,
    counters: LinkCounters,
}

/// Faults of a plan applied link by link.
#[derive(Debug, Clone)]
pub struct Engine {
    plan: ChaosPlan,
    channel: Channel,
    links: BTreeMap<(usize, usize), Link>,
}

fn stream(from: usize, to: usize) -> u64 {
    ((from as u64) << 32) | to as u64
}

impl Engine {
    /// An engine for the agent-to-agent faults of a plan (the transparent plan passes every
    /// message).
    pub fn new(plan: ChaosPlan) -> Self {
        Self::for_channel(plan, Channel::Agents)
    }

    /// An engine for the faults of one channel of a plan (links of the sensor channel are
    /// (0, i), of the actuator channel (i, 0): their streams never meet the agents' links).
    pub fn for_channel(plan: ChaosPlan, channel: Channel) -> Self {
        Self { plan, channel, links: BTreeMap::new() }
    }

    /// The plan in force.
    pub fn plan(&self) -> &ChaosPlan {
        &self.plan
    }

    /// Replaces the plan: every link restarts its stream from the new seed and its
    /// Gilbert-Elliott chains from the good state; counters are kept.
    pub fn set_plan(&mut self, plan: ChaosPlan) {
        let seed = plan.seed;
        let n_faults = plan.faults.len();
        self.plan = plan;
        for (&(j, i), l) in &mut self.links {
            l.rng = Self::rng(seed, j, i);
            l.bad = vec![false; n_faults];
        }
    }

    fn rng(seed: u64, from: usize, to: usize) -> ChaCha8Rng {
        let mut r = ChaCha8Rng::seed_from_u64(seed);
        r.set_stream(stream(from, to));
        r
    }

    /// The faults active on j -> i at time t.
    pub fn active<'a>(&'a self, from: usize, to: usize, t: f64) -> impl Iterator<Item = &'a Fault> + 'a {
        self.plan.faults.iter().filter(move |f| f.channel == self.channel && f.active(t) && f.scope.hits(from, to))
    }

    /// Decides the fate of one message sent on j -> i (1-based) at time t, with the link
    /// weight in force (for the counters), and counts it.
    pub fn decide(&mut self, from: usize, to: usize, t: f64, weight: f64) -> Verdict {
        let (seed, faults) = (self.plan.seed, &self.plan.faults);
        let link = self.links.entry((from, to)).or_insert_with(|| Link {
            rng: Self::rng(seed, from, to),
            bad: vec![false; faults.len()],
            counters: LinkCounters { from, to, ..Default::default() },
        });
        let mut v = Verdict::PASS;
        let mut dropped = false;
        for (k, f) in faults.iter().enumerate() {
            if !(f.channel == self.channel && f.active(t) && f.scope.hits(from, to)) {
                continue;
            }
            // A fault that cannot act (a rate of 0, a delay without jitter's noise) draws
            // nothing: a fault of magnitude 0 is the same run as no fault (a sweep's corner).
            match f.effect {
                Effect::Partition => dropped = true,
                Effect::Loss { rate } if rate <= 0.0 => {}
                Effect::Duplicate { rate } | Effect::Reorder { rate, .. } if rate <= 0.0 => {}
                Effect::Delay { fixed_s, jitter_s, .. } if jitter_s <= 0.0 => v.delay_s += fixed_s,
                Effect::Loss { rate } => dropped |= link.rng.random::<f64>() < rate,
                Effect::GilbertElliott { p, r, loss_good, loss_bad } => {
                    let bad = link.bad[k];
                    dropped |= link.rng.random::<f64>() < if bad { loss_bad } else { loss_good };
                    let flip = link.rng.random::<f64>() < if bad { r } else { p };
                    link.bad[k] = bad != flip;
                }
                Effect::Delay { fixed_s, jitter_s, jitter } => {
                    let noise = match jitter {
                        Jitter::Uniform => (2.0 * link.rng.random::<f64>() - 1.0) * jitter_s,
                        Jitter::Normal => jitter_s * standard_normal(&mut link.rng),
                    };
                    v.delay_s += fixed_s + noise;
                }
                Effect::Duplicate { rate } => {
                    if link.rng.random::<f64>() < rate {
                        v.copies = 2;
                    }
                }
                Effect::Reorder { rate, gap_s } => {
                    if link.rng.random::<f64>() < rate {
                        v.reordered = true;
                        v.delay_s += gap_s;
                    }
                }
            }
        }
        v.delay_s = v.delay_s.max(0.0);
        let c = &mut link.counters;
        c.weight = weight;
        if dropped {
            v.copies = 0;
            c.dropped += 1;
        } else {
            c.forwarded += u64::from(v.copies);
            c.delayed += u64::from(v.delay_s > 0.0);
            c.duplicated += u64::from(v.copies > 1);
            c.reordered += u64::from(v.reordered);
        }
        v
    }

    /// Counters of every link that carried a message, ordered by (from, to).
    pub fn counters(&self) -> impl Iterator<Item = &LinkCounters> {
        self.links.values().map(|l| &l.counters)
    }
}

/// A standard normal draw (Box-Muller; two uniforms per draw keeps the stream simple).
fn standard_normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1 = 1.0 - rng.random::<f64>(); // (0, 1]: ln is finite
    let u2 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Per-link counters of the relay (also served in `chaos/state`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LinkCounters {
    /// Sender j.
    pub from: usize,
    /// Receiver i.
    pub to: usize,
    /// a_ij now.
    pub weight: f64,
    /// Messages delivered (a duplicated message counts twice).
    pub forwarded: u64,
    /// Messages dropped on this link.
    pub dropped: u64,
    /// Messages delayed.
    pub delayed: u64,
    /// Messages duplicated.
    pub duplicated: u64,
    /// Messages reordered.
    pub reordered: u64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::faults::plan::{Fault, Scope};

    fn engine(seed: u64, effect: Effect) -> Engine {
        Engine::new(ChaosPlan {
            kernel: Vec::new(),
            seed,
            faults: vec![Fault {
                channel: Channel::Agents,
                from_s: 0.0,
                until_s: f64::INFINITY,
                scope: Scope::Fleet,
                effect,
            }],
        })
    }

    /// Wilson score interval half-width check: |p̂ - p| within 4.5 standard errors.
    fn within(measured: f64, p: f64, n: usize) -> bool {
        (measured - p).abs() <= 4.5 * (p * (1.0 - p) / n as f64).sqrt()
    }

    #[test]
    fn a_fault_of_magnitude_zero_is_no_fault() {
        let fault = |effect| Fault {
            channel: Channel::Agents,
            from_s: 0.0,
            until_s: f64::INFINITY,
            scope: Scope::Fleet,
            effect,
        };
        let run = |faults: Vec<Fault>| {
            let mut e = Engine::new(ChaosPlan { kernel: Vec::new(), seed: 7, faults });
            (0..2000).map(|_| e.decide(1, 2, 0.0, 1.0)).collect::<Vec<_>>()
        };
        let loss = || fault(Effect::Loss { rate: 0.3 });
        let jitter = || fault(Effect::Delay { fixed_s: 0.05, jitter_s: 0.01, jitter: Jitter::Uniform });
        let alone = run(vec![loss(), jitter()]);
        let zeros = [
            Effect::Loss { rate: 0.0 },
            Effect::Duplicate { rate: 0.0 },
            Effect::Reorder { rate: 0.0, gap_s: 0.005 },
            Effect::Delay { fixed_s: 0.0, jitter_s: 0.0, jitter: Jitter::Normal },
        ];
        for z in zeros {
            assert_eq!(run(vec![fault(z), loss(), jitter()]), alone, "{z:?} changed the other faults' draws");
        }
        // A fixed delay without jitter adds its delay and draws nothing either.
        let fixed =
            run(vec![fault(Effect::Delay { fixed_s: 0.1, jitter_s: 0.0, jitter: Jitter::Uniform }), loss(), jitter()]);
        for (a, b) in fixed.iter().zip(&alone) {
            assert_eq!(a.copies, b.copies);
            assert!((a.delay_s - b.delay_s - 0.1).abs() < 1e-12 || a.copies == 0);
        }
        // And a loss that can act does draw: the same plan with 0.3 loss first differs.
        assert_ne!(run(vec![fault(Effect::Loss { rate: 0.3 }), loss(), jitter()]), alone);
    }

    #[test]
    fn bernoulli_loss_rate_is_within_its_confidence_interval() {
        let mut e = engine(1, Effect::Loss { rate: 0.1 });
        let n = 200_000;
        let lost = (0..n).filter(|_| e.decide(1, 2, 0.0, 1.0).copies == 0).count();
        assert!(within(lost as f64 / n as f64, 0.1, n), "measured {}", lost as f64 / n as f64);
        let c = e.counters().next().unwrap();
        assert_eq!(c.dropped as usize, lost);
        assert_eq!((c.forwarded + c.dropped) as usize, n);
    }

    #[test]
    fn gilbert_elliott_loses_its_stationary_rate_in_bursts_of_mean_one_over_r() {
        let (p, r) = (0.1, 0.3);
        let mut e = engine(2, Effect::GilbertElliott { p, r, loss_good: 0.0, loss_bad: 1.0 });
        let n = 300_000;
        let lost: Vec<bool> = (0..n).map(|_| e.decide(3, 1, 0.0, 1.0).copies == 0).collect();
        let rate = lost.iter().filter(|&&l| l).count() as f64 / n as f64;
        assert!((rate - 0.25).abs() < 0.01, "loss {rate}");
        let bursts = lost.windows(2).filter(|w| !w[0] && w[1]).count();
        let mean_burst = lost.iter().filter(|&&l| l).count() as f64 / bursts as f64;
        assert!((mean_burst - 1.0 / r).abs() < 0.1, "mean burst {mean_burst}");
        // Bursty, not independent: P(loss | previous lost) is 1 - r, far above the mean.
        let after_loss = lost.windows(2).filter(|w| w[0]).count();
        let both = lost.windows(2).filter(|w| w[0] && w[1]).count();
        assert!((both as f64 / after_loss as f64 - (1.0 - r)).abs() < 0.01);
    }

    #[test]
    fn delays_have_the_configured_mean_and_spread() {
        for jitter in [Jitter::Uniform, Jitter::Normal] {
            let mut e = engine(3, Effect::Delay { fixed_s: 0.02, jitter_s: 0.005, jitter });
            let d: Vec<f64> = (0..100_000).map(|_| e.decide(1, 2, 0.0, 1.0).delay_s).collect();
            let mean = d.iter().sum::<f64>() / d.len() as f64;
            let var = d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / d.len() as f64;
            let sd = match jitter {
                Jitter::Uniform => 0.005 / 3f64.sqrt(),
                Jitter::Normal => 0.005,
            };
            assert!((mean - 0.02).abs() < 1e-4, "{jitter:?} mean {mean}");
            assert!((var.sqrt() - sd).abs() < 1e-4, "{jitter:?} sd {}", var.sqrt());
            if jitter == Jitter::Uniform {
                assert!(d.iter().all(|&x| (0.015..=0.025).contains(&x)));
            }
        }
    }

    #[test]
    fn same_seed_same_draws_other_seed_other_draws_links_independent() {
        let draws = |seed, order: &[(usize, usize)]| {
            let mut e = engine(seed, Effect::Loss { rate: 0.5 });
            let mut out = BTreeMap::<(usize, usize), Vec<u8>>::new();
            for _ in 0..64 {
                for &(j, i) in order {
                    out.entry((j, i)).or_default().push(e.decide(j, i, 0.0, 1.0).copies);
                }
            }
            out
        };
        let a = draws(7, &[(1, 2), (2, 1)]);
        assert_eq!(a, draws(7, &[(2, 1), (1, 2)]), "the order links are served in must not matter");
        assert_ne!(a, draws(8, &[(1, 2), (2, 1)]));
        assert_ne!(a[&(1, 2)], a[&(2, 1)]);
    }

    #[test]
    fn windows_scopes_duplicates_reorders_and_partitions() {
        let mut e = Engine::new(ChaosPlan {
            kernel: Vec::new(),
            seed: 0,
            faults: vec![
                Fault {
                    channel: Channel::Agents,
                    from_s: 1.0,
                    until_s: 2.0,
                    scope: Scope::Agents(vec![4]),
                    effect: Effect::Partition,
                },
                Fault {
                    channel: Channel::Agents,
                    from_s: 0.0,
                    until_s: f64::INFINITY,
                    scope: Scope::Links(vec![(1, 2)]),
                    effect: Effect::Duplicate { rate: 1.0 },
                },
                Fault {
                    channel: Channel::Agents,
                    from_s: 0.0,
                    until_s: f64::INFINITY,
                    scope: Scope::Links(vec![(2, 1)]),
                    effect: Effect::Reorder { rate: 1.0, gap_s: 0.005 },
                },
            ],
        });
        assert_eq!(e.decide(4, 1, 0.5, 1.0), Verdict::PASS);
        assert_eq!(e.decide(4, 1, 1.5, 1.0).copies, 0);
        assert_eq!(e.decide(1, 4, 1.5, 1.0).copies, 0);
        assert_eq!(e.decide(4, 1, 2.0, 1.0), Verdict::PASS, "healed at until_s");
        assert_eq!(e.decide(1, 2, 0.0, 1.0).copies, 2);
        let v = e.decide(2, 1, 0.0, 1.0);
        assert!(v.reordered && (v.delay_s - 0.005).abs() < 1e-15);
        let c: Vec<_> = e.counters().cloned().collect();
        let get = |j, i| c.iter().find(|c| c.from == j && c.to == i).unwrap();
        assert_eq!((get(4, 1).dropped, get(4, 1).forwarded), (1, 2));
        assert_eq!((get(1, 2).duplicated, get(1, 2).forwarded), (1, 2));
        assert_eq!((get(2, 1).reordered, get(2, 1).delayed), (1, 1));
    }
}
