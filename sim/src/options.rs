//! The options of a run, shared by the sampled, relayed and continuous runners (a leaf
//! module: every runner imports it, it imports none).

/// Options of an in-process run.
pub struct RunOptions<'a> {
    /// Keep q at every tick for the settling times (off for huge benchmark fleets).
    pub settling_history: bool,
    /// Called every `progress_every` ticks with (tick, total ticks), from the run's thread.
    pub progress: Option<&'a (dyn Fn(usize, usize) + Sync)>,
    /// Ticks between progress calls.
    pub progress_every: usize,
    /// Threads of the sampled in-process run ([`crate::inprocess::run`] without faults): 0 =
    /// as many as the machine has for large fleets, one below
    /// [`crate::parallel::AUTO_MIN_ROBOTS`] robots ([`crate::parallel::auto_threads`]). Any
    /// count gives the same run bit for bit. The in-process twin and the continuous law run on
    /// one thread.
    pub threads: usize,
}

impl Default for RunOptions<'_> {
    fn default() -> Self {
        Self { settling_history: true, progress: None, progress_every: 1000, threads: 0 }
    }
}
