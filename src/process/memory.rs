//! A child's memory as the kernel counts it: its peak resident set (`VmHWM` in
//! `/proc/<pid>/status`, and its descendants' `VmRSS`, read while it runs, since it is gone
//! once reaped) and the limit it
//! runs under (the cgroup's `memory.max`, else the machine's `MemTotal`), so that a child
//! killed by SIGKILL near that limit can be called "likely out of memory".

use std::path::{Path, PathBuf};

/// The peak resident set of a live process in bytes (`VmHWM`), or None when it is gone.
pub fn peak_rss(pid: u32) -> Option<u64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status_kb(&text, "VmHWM:").map(|kb| kb * 1024)
}

/// The memory of a child's process tree now, for its peak: the leader's own peak (`VmHWM`) or
/// the resident sets (`VmRSS`) of the leader and every descendant added up, whichever is larger
/// (a shell or a child `vq3d-colmap` whose own child does the work). None when it is gone.
pub fn tree_rss(pid: u32) -> Option<u64> {
    let leader = peak_rss(pid)?;
    let (mut sum, mut stack, mut visited) = (0u64, vec![pid], 0usize);
    while let Some(p) = stack.pop() {
        visited += 1;
        if visited > 4096 {
            break;
        }
        if let Ok(text) = std::fs::read_to_string(format!("/proc/{p}/status")) {
            sum += status_kb(&text, "VmRSS:").unwrap_or(0) * 1024;
        }
        let Ok(tasks) = std::fs::read_dir(format!("/proc/{p}/task")) else { continue };
        for t in tasks.flatten() {
            if let Ok(kids) = std::fs::read_to_string(t.path().join("children")) {
                stack.extend(kids.split_whitespace().filter_map(|k| k.parse::<u32>().ok()));
            }
        }
    }
    Some(leader.max(sum))
}

/// A `Key:   1234 kB` field of `/proc/<pid>/status` or `/proc/meminfo`, in kB.
fn status_kb(text: &str, key: &str) -> Option<u64> {
    let rest = text.lines().find_map(|l| l.strip_prefix(key))?;
    rest.split_whitespace().next()?.parse().ok()
}

/// The memory limit this process (and so its children) runs under, with where it comes from:
/// the nearest cgroup limit below the machine's memory (v2 `memory.max`, or v1's
/// `memory.limit_in_bytes`, whose "unlimited" is a huge number), else `MemTotal`.
pub fn memory_limit() -> Option<(u64, String)> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let total = status_kb(&text, "MemTotal:")? * 1024;
    let own = std::fs::read_to_string("/proc/self/cgroup").unwrap_or_default();
    for line in own.lines() {
        // `0::/path` (v2) or `4:memory:/path` (v1).
        let mut parts = line.splitn(3, ':');
        let (_, controllers, rel) = (parts.next(), parts.next().unwrap_or(""), parts.next().unwrap_or(""));
        let (root, file) = match controllers {
            "" => ("/sys/fs/cgroup", "memory.max"),
            c if c.split(',').any(|c| c == "memory") => ("/sys/fs/cgroup/memory", "memory.limit_in_bytes"),
            _ => continue,
        };
        if let Some(l) = cgroup_limit(Path::new(root), rel.trim().trim_start_matches('/'), file)
            && l.0 < total
        {
            return Some(l);
        }
    }
    Some((total, "MemTotal".to_string()))
}

/// The nearest `file` holding a number, from `root/rel` up to `root`.
fn cgroup_limit(root: &Path, rel: &str, file: &str) -> Option<(u64, String)> {
    let mut dir: PathBuf = root.join(rel);
    loop {
        let f = dir.join(file);
        if let Ok(v) = std::fs::read_to_string(&f)
            && let Ok(n) = v.trim().parse::<u64>()
        {
            return Some((n, f.display().to_string()));
        }
        if dir == root || !dir.pop() {
            return None;
        }
    }
}

/// A peak this close to the limit (or above) reads as the kernel's out-of-memory kill.
pub const NEAR_LIMIT: f64 = 0.8;

/// `12.3 MB`, `1.20 GB`: sizes in messages (decimal units, like `df -H`).
pub fn human_bytes(b: u64) -> String {
    let b = b as f64;
    if b >= 1e9 {
        format!("{:.2} GB", b / 1e9)
    } else if b >= 1e6 {
        format!("{:.1} MB", b / 1e6)
    } else if b >= 1e3 {
        format!("{:.0} kB", b / 1e3)
    } else {
        format!("{b:.0} B")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn own_peak_and_a_limit_are_read() {
        let me = peak_rss(std::process::id()).unwrap();
        assert!(me > 1_000_000, "{me}");
        let (limit, from) = memory_limit().unwrap();
        assert!(limit > me, "{limit} from {from}");
        assert_eq!(status_kb("Name:\tx\nVmHWM:\t  2048 kB\n", "VmHWM:"), Some(2048));
        assert_eq!(human_bytes(52_428_800), "52.4 MB");
    }
}
