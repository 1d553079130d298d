//! Peak resident memory of this process, from the kernel's high-water mark (`VmHWM`), for
//! every suite's tables.

/// Peak resident memory per measurement.
pub(crate) mod rss {
    /// Resets the kernel's high-water mark of this process; false where it is refused.
    pub fn reset() -> bool {
        std::fs::write("/proc/self/clear_refs", "5").is_ok()
    }

    /// KiB to MiB.
    pub fn mb(kb: Option<u64>) -> Option<f64> {
        kb.map(|k| k as f64 / 1024.0)
    }

    /// `VmHWM` in KiB.
    pub fn peak_kb() -> Option<u64> {
        let status = std::fs::read_to_string("/proc/self/status").ok()?;
        let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
        line.split_whitespace().nth(1)?.parse().ok()
    }

    /// Runs `f` with the mark reset first; its result and the process's peak in KiB while `f`
    /// ran (none where the kernel does not allow the reset). The peak includes what the process
    /// already holds, memory the allocator keeps from earlier work among it; the compare suite
    /// runs each case in a fresh process for that reason.
    pub fn during<T>(f: impl FnOnce() -> anyhow::Result<T>) -> anyhow::Result<(T, Option<u64>)> {
        let ok = reset();
        let out = f()?;
        Ok((out, if ok { peak_kb() } else { None }))
    }
}

/// A peak in MiB for a table cell.
pub(crate) fn mib(mb: Option<f64>) -> String {
    mb.map_or_else(|| "–".into(), |m| format!("{m:.0} MiB"))
}
