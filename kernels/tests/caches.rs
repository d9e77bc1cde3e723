//! The cache sizes the blocking is derived from (`gemm::params::caches`, read from `cpuid`) against what the
//! Linux kernel reports for the same CPU in sysfs, where both exist.

use phasewise_kernels::gemm::params::{caches, TUNED_CACHES};

/// `"48K"` -> 49152 (sysfs's `size` format).
fn parse_size(s: &str) -> Option<usize> {
    let s = s.trim();
    let (num, mult) = match s.strip_suffix('K') {
        Some(n) => (n, 1 << 10),
        None => match s.strip_suffix('M') {
            Some(n) => (n, 1 << 20),
            None => (s, 1),
        },
    };
    num.parse::<usize>().ok().map(|n| n * mult)
}

/// (level, type) -> size of cpu0's caches from sysfs, if this is Linux with that interface.
fn sysfs_cache(level: u32, kinds: &[&str]) -> Option<usize> {
    for i in 0..8 {
        let dir = format!("/sys/devices/system/cpu/cpu0/cache/index{i}");
        let read = |f: &str| std::fs::read_to_string(format!("{dir}/{f}")).ok();
        let (Some(l), Some(t), Some(sz)) = (read("level"), read("type"), read("size")) else { continue };
        if l.trim().parse::<u32>().ok() == Some(level) && kinds.contains(&t.trim()) {
            return parse_size(&sz);
        }
    }
    None
}

#[test]
fn detected_caches_match_the_kernel_and_are_plausible() {
    let c = caches();
    eprintln!("caches: L1d {} KiB, L2 {} KiB, detected {}", c.l1d >> 10, c.l2 >> 10, c.detected);
    assert!(c.l1d >= 16 << 10 && c.l1d <= 256 << 10, "L1d {} bytes", c.l1d);
    assert!(c.l2 >= 256 << 10 && c.l2 <= 16 << 20, "L2 {} bytes", c.l2);
    if !c.detected {
        assert_eq!(c, TUNED_CACHES);
        eprintln!("cpuid gave no cache parameters here; the tuned defaults are used");
        return;
    }
    match (sysfs_cache(1, &["Data"]), sysfs_cache(2, &["Unified", "Data"])) {
        (Some(l1d), Some(l2)) => {
            assert_eq!(c.l1d, l1d, "L1d from cpuid {} vs sysfs {}", c.l1d, l1d);
            assert_eq!(c.l2, l2, "L2 from cpuid {} vs sysfs {}", c.l2, l2);
        }
        _ => eprintln!("no sysfs cache description here: only the plausibility check ran"),
    }
}
