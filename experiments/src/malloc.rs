//! glibc malloc settings for libtorch's working set. A forward pass allocates and frees
//! tensors of a few MB each; with glibc's defaults those are mmapped and returned to the
//! kernel at every free, so every pass pays page faults and page zeroing again (a quarter of
//! the time of PlanTF planning in `perf`). Serving blocks up to 32 MiB from the heap and
//! keeping up to 1 GiB of freed memory for reuse makes batched PlanTF planning about 25 %
//! faster (`gapsim bench planner`, docs/benchmarks.md). Same effect as the environment
//! variables `MALLOC_MMAP_THRESHOLD_` and `MALLOC_TRIM_THRESHOLD_`, which take precedence.

/// Applies the settings (glibc only; elsewhere nothing happens).
pub fn tune_for_torch() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        let set = |var: &str| std::env::var_os(var).is_some();
        // SAFETY: mallopt only changes allocator parameters; called before any thread starts
        unsafe {
            if !set("MALLOC_MMAP_THRESHOLD_") {
                libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
            }
            if !set("MALLOC_TRIM_THRESHOLD_") {
                libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
            }
        }
    }
}
