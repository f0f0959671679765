//! The machine a benchmark ran on, recorded in its JSON: the CPU model, its cache levels and the
//! load when the run started and ended. Figures move with the machine (the same binary has moved
//! 3x between sessions), so every bench says where it was measured.

use std::path::Path;

use serde::Serialize;

/// The CPU, its caches and the load around one benchmark run.
#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    /// `model name` of `/proc/cpuinfo` (`unknown` where there is none).
    pub cpu: String,
    /// Logical CPUs this process may run on.
    pub threads: usize,
    /// The cache levels of CPU 0, from `/sys/devices/system/cpu/cpu0/cache` (empty where absent).
    pub caches: Vec<Cache>,
    /// The vector instruction sets this CPU has among [`ISA`], detected at run time.
    pub isa: Vec<&'static str>,
    /// 1-minute load average (`/proc/loadavg`) when [`Machine::read`] ran; `None` where unreadable.
    pub load_before: Option<f64>,
    /// The same when the run ended ([`Machine::finish`]).
    pub load_after: Option<f64>,
}

/// One cache of CPU 0.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Cache {
    /// 1, 2, 3...
    pub level: u32,
    /// `Data`, `Instruction` or `Unified`.
    pub kind: String,
    /// Size in KiB.
    pub size_kib: u64,
    /// How many logical CPUs share it (from `shared_cpu_list`).
    pub shared_by: usize,
}

/// This machine's CPU model, from `/proc/cpuinfo` (`unknown` where there is none).
fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|text| {
            text.lines().find_map(|l| {
                l.strip_prefix("model name").map(|v| v.trim_start_matches([' ', '\t', ':']).to_string())
            })
        })
        .unwrap_or_else(|| "unknown".into())
}

impl Machine {
    /// Reads this machine at the start of a run.
    pub fn read() -> Machine {
        Machine {
            cpu: cpu_model(),
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
            caches: caches(Path::new("/sys/devices/system/cpu/cpu0/cache")),
            isa: isa(),
            load_before: load_average(),
            load_after: None,
        }
    }

    /// Records the load at the end of the run.
    pub fn finish(mut self) -> Machine {
        self.load_after = load_average();
        self
    }

    /// One line for a bench's console and markdown output, e.g. `AMD EPYC, 2 threads, L1d 48 KiB,
    /// L2 1024 KiB, L3 32768 KiB, avx2 fma avx512f, load 0.10 -> 1.95`.
    pub fn summary(&self) -> String {
        let mut parts = vec![self.cpu.clone(), format!("{} threads", self.threads)];
        for c in self.caches.iter().filter(|c| c.kind != "Instruction") {
            let name = if c.kind == "Data" { format!("L{}d", c.level) } else { format!("L{}", c.level) };
            parts.push(format!("{name} {} KiB", c.size_kib));
        }
        let load = |l: Option<f64>| l.map_or_else(|| "?".to_string(), |v| format!("{v:.2}"));
        if !self.isa.is_empty() {
            parts.push(self.isa.join(" "));
        }
        parts.push(format!("load {} -> {}", load(self.load_before), load(self.load_after)));
        parts.join(", ")
    }
}

/// The instruction sets [`Machine::isa`] looks for: the vector widths, and the int8 (VNNI) and
/// half-precision (BF16, FP16) dot products that reduced-precision kernels use.
pub const ISA: [&str; 10] = [
    "avx2",
    "fma",
    "f16c",
    "avx512f",
    "avx512bw",
    "avx512vl",
    "avx512vnni",
    "avx512bf16",
    "avx512fp16",
    "avxvnni",
];

/// The members of [`ISA`] this CPU has (`std::arch::is_x86_feature_detected!`; none off x86-64).
pub fn isa() -> Vec<&'static str> {
    #[cfg(target_arch = "x86_64")]
    {
        let has = [
            std::arch::is_x86_feature_detected!("avx2"),
            std::arch::is_x86_feature_detected!("fma"),
            std::arch::is_x86_feature_detected!("f16c"),
            std::arch::is_x86_feature_detected!("avx512f"),
            std::arch::is_x86_feature_detected!("avx512bw"),
            std::arch::is_x86_feature_detected!("avx512vl"),
            std::arch::is_x86_feature_detected!("avx512vnni"),
            std::arch::is_x86_feature_detected!("avx512bf16"),
            std::arch::is_x86_feature_detected!("avx512fp16"),
            std::arch::is_x86_feature_detected!("avxvnni"),
        ];
        ISA.into_iter().zip(has).filter(|(_, h)| *h).map(|(n, _)| n).collect()
    }
    #[cfg(not(target_arch = "x86_64"))]
    Vec::new()
}

fn load_average() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/loadavg").ok()?;
    text.split_whitespace().next()?.parse().ok()
}

/// The caches listed under `dir` (`index0`, `index1`, ... each with `level`, `type`, `size` and
/// `shared_cpu_list`), in index order; unreadable entries are skipped.
fn caches(dir: &Path) -> Vec<Cache> {
    let read = |p: &Path, f: &str| std::fs::read_to_string(p.join(f)).ok().map(|s| s.trim().to_string());
    let mut out = Vec::new();
    for i in 0.. {
        let index = dir.join(format!("index{i}"));
        if !index.is_dir() {
            break;
        }
        let (Some(level), Some(kind), Some(size)) =
            (read(&index, "level"), read(&index, "type"), read(&index, "size"))
        else {
            continue;
        };
        let (Ok(level), Some(size_kib)) = (level.parse(), parse_size_kib(&size)) else { continue };
        let shared_by = read(&index, "shared_cpu_list").map_or(1, |l| count_cpus(&l));
        out.push(Cache { level, kind, size_kib, shared_by });
    }
    out
}

/// `"48K"` -> 48, `"32M"` -> 32768, `"512"` (bytes) -> 0.
fn parse_size_kib(text: &str) -> Option<u64> {
    let (digits, unit) = text.split_at(text.find(|c: char| !c.is_ascii_digit()).unwrap_or(text.len()));
    let n: u64 = digits.parse().ok()?;
    match unit {
        "K" => Some(n),
        "M" => Some(n * 1024),
        "G" => Some(n * 1024 * 1024),
        "" => Some(n / 1024),
        _ => None,
    }
}

/// `"0-3,8,10-11"` -> 7.
fn count_cpus(list: &str) -> usize {
    list.split(',')
        .filter(|p| !p.is_empty())
        .map(|p| match p.split_once('-') {
            Some((a, b)) => match (a.parse::<usize>(), b.parse::<usize>()) {
                (Ok(a), Ok(b)) if b >= a => b - a + 1,
                _ => 1,
            },
            None => 1,
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_and_cpu_lists_parse_as_sysfs_writes_them() {
        assert_eq!(parse_size_kib("48K"), Some(48));
        assert_eq!(parse_size_kib("32M"), Some(32 * 1024));
        assert_eq!(parse_size_kib("2048"), Some(2));
        assert_eq!(parse_size_kib("1X"), None);
        assert_eq!(count_cpus("0-3,8,10-11"), 7);
        assert_eq!(count_cpus("0"), 1);
    }

    #[test]
    fn caches_are_read_from_a_sysfs_like_folder_in_index_order() {
        let dir = std::env::temp_dir().join(format!("tempo-machine-{}", std::process::id()));
        for (i, (level, kind, size, shared)) in
            [("1", "Data", "48K", "0-1"), ("1", "Instruction", "32K", "0-1"), ("3", "Unified", "32M", "0-7")]
                .into_iter()
                .enumerate()
        {
            let d = dir.join(format!("index{i}"));
            std::fs::create_dir_all(&d).unwrap();
            for (f, v) in [("level", level), ("type", kind), ("size", size), ("shared_cpu_list", shared)] {
                std::fs::write(d.join(f), format!("{v}\n")).unwrap();
            }
        }
        let got = caches(&dir);
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(got.len(), 3);
        assert_eq!(got[0], Cache { level: 1, kind: "Data".into(), size_kib: 48, shared_by: 2 });
        assert_eq!(got[2], Cache { level: 3, kind: "Unified".into(), size_kib: 32768, shared_by: 8 });
        let m = Machine {
            cpu: "X".into(),
            threads: 2,
            caches: got,
            isa: vec!["avx2"],
            load_before: Some(0.5),
            load_after: None,
        };
        assert_eq!(m.summary(), "X, 2 threads, L1d 48 KiB, L3 32768 KiB, avx2, load 0.50 -> ?");
    }
}
