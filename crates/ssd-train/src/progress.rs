//! [`Progress`]: how long work (dataset generation, training) reports as it goes, without the
//! library knowing of terminals.

/// What long work tells its caller as it goes: a progress bar in a terminal, nothing by default
/// (`&()`).
pub trait Progress: Sync {
    /// Work of `len` units called `what` begins, `done` of them already done (a resumed run).
    fn begin(&self, _what: &str, _len: u64, _done: u64) {}
    /// `done` units are done; `note` when there is something new to show beside the count.
    fn advance(&self, _done: u64, _note: Option<String>) {}
    /// The work has ended.
    fn end(&self) {}
}

impl Progress for () {}
