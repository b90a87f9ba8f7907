//! The deterministic mutation test of the readers: seeded byte flips, byte runs set at
//! random, truncations, lengths written over the data (0, 1, 2^31, 2^32-1, 2^64-1, ...),
//! inserted, deleted and duplicated runs, on LAS and LAZ seeds written by laspy + lazrs,
//! MCAP seeds written by mcap-ros2-support (zstd and lz4 chunks; tests/data/README.md)
//! and text seeds. Every case is read to the end (MCAP: half of them through the TF tree
//! into frame `map`) and must end in `Ok` or a one-line error naming the file, never a
//! panic; the global allocator aborts the process, naming the case, when one allocation
//! exceeds `ALLOC_MAX` or the live total `LIVE_MAX`. Prints the counts; fails on any
//! panic, unclear error, or fewer than `CASES_MIN` cases.
//!
//! Run alone: `cargo test -p kerrain-io --test mutation` (seed: `KERRAIN_MUTATION_SEED`).

use std::alloc::{GlobalAlloc, Layout, System};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use kerrain_io::mcap::McapOptions;
use kerrain_io::points;

/// Largest single allocation a case may make (bytes).
const ALLOC_MAX: usize = 64 << 20;
/// Most bytes live at once.
const LIVE_MAX: usize = 512 << 20;
/// The least number of cases the test must run.
const CASES_MIN: usize = 20_000;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static LARGEST: AtomicUsize = AtomicUsize::new(0);
static CASE: AtomicUsize = AtomicUsize::new(usize::MAX);

struct Capped;

/// Writes `n` in decimal to stderr without allocating.
fn put_number(err: &mut std::io::Stderr, mut n: usize) {
    let mut buf = [0u8; 20];
    let mut i = buf.len();
    loop {
        i -= 1;
        buf[i] = b'0' + (n % 10) as u8;
        n /= 10;
        if n == 0 {
            break;
        }
    }
    let _ = err.write_all(&buf[i..]);
}

fn over_bound(size: usize) -> ! {
    let mut err = std::io::stderr();
    let _ = err.write_all(b"mutation: case ");
    put_number(&mut err, CASE.load(Ordering::Relaxed));
    let _ = err.write_all(b" allocates ");
    put_number(&mut err, size);
    let _ = err.write_all(b" bytes, beyond the bound\n");
    std::process::abort()
}

fn account(size: usize) {
    let live = LIVE.fetch_add(size, Ordering::Relaxed) + size;
    if size > ALLOC_MAX || live > LIVE_MAX {
        over_bound(size);
    }
    LARGEST.fetch_max(size, Ordering::Relaxed);
}

unsafe impl GlobalAlloc for Capped {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        account(layout.size());
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        account(layout.size());
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
        account(new_size);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Capped = Capped;

/// splitmix64: a seeded, dependency-free generator.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// Values written over the data as lengths and counts.
const LENGTHS: [u64; 12] = [
    0,
    1,
    2,
    12,
    255,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_ffff,
    0x1_0000_0001,
    8_000_000_000,
    i64::MAX as u64,
    u64::MAX,
];

/// Tokens inserted into text seeds.
const TOKENS: [&str; 14] = [
    "nan", "inf", "1e400", "1e-400", "-", ",", ";", "\0", "\u{feff}", "\"", "x,y,z", "5,12", "\n",
    "1e308",
];

/// Where a mutation lands: the header, the end (LAZ chunk table, MCAP summary) or anywhere.
fn offset(rng: &mut Rng, len: usize) -> usize {
    match rng.below(4) {
        0 | 1 => rng.below(len.min(400) + 1),
        2 => len.saturating_sub(1 + rng.below(32)),
        _ => rng.below(len + 1),
    }
}

fn mutate(seed: &[u8], rng: &mut Rng, text: bool) -> Vec<u8> {
    let mut b = seed.to_vec();
    for _ in 0..1 + rng.below(3) {
        let len = b.len();
        match rng.below(if text { 8 } else { 7 }) {
            0 => {
                for _ in 0..1 + rng.below(4) {
                    if len > 0 {
                        let at = offset(rng, len - 1).min(len - 1);
                        b[at] ^= 1 << rng.below(8);
                    }
                }
            }
            1 => {
                for _ in 0..1 + rng.below(8) {
                    if len > 0 {
                        let at = offset(rng, len - 1).min(len - 1);
                        b[at] = rng.next() as u8;
                    }
                }
            }
            2 => b.truncate(rng.below(len + 1)),
            3 => {
                let v = LENGTHS[rng.below(LENGTHS.len())].to_le_bytes();
                let width = [2, 4, 8][rng.below(3)];
                let at = offset(rng, len).min(len.saturating_sub(width));
                for (k, byte) in v[..width].iter().enumerate() {
                    if let Some(slot) = b.get_mut(at + k) {
                        *slot = *byte;
                    }
                }
            }
            4 => {
                let at = offset(rng, len).min(len);
                let run: Vec<u8> = (0..1 + rng.below(16)).map(|_| rng.next() as u8).collect();
                b.splice(at..at, run);
            }
            5 => {
                let at = rng.below(len + 1);
                let end = (at + 1 + rng.below(64)).min(len);
                b.drain(at..end);
            }
            6 => {
                let from = rng.below(len + 1);
                let end = (from + 1 + rng.below(64)).min(len);
                let run = b[from..end].to_vec();
                let at = rng.below(len + 1);
                b.splice(at..at, run);
            }
            _ => {
                let t = TOKENS[rng.below(TOKENS.len())].as_bytes();
                let at = rng.below(len + 1);
                b.splice(at..at, t.iter().copied());
            }
        }
    }
    b
}

/// Reads `path` to the end: the number of points, or the error's text.
fn read(path: &Path, options: &McapOptions) -> Result<u64, String> {
    let mut r = points::open_with(path, options).map_err(|e| e.to_string())?;
    let mut n = 0u64;
    while let Some(c) = r.next_chunk(1 << 12).map_err(|e| e.to_string())? {
        n += c.len() as u64;
    }
    Ok(n)
}

const TEXT_SEEDS: [&str; 4] = [
    "# points\n1.5 2.5 3.5\n4 5 6 7\n\n-1e3 2e-2 0.125\n",
    "id,easting,northing,elev\n1,500000.1,4000000.2,101.5\n2,500001,4000001,102\n",
    "\u{feff}\"x\";\"y\";\"z\"\n1;2;3\n4;5;6\n",
    "x\ty\tz\tintensity\n10\t20\t30\t1\n11\t21\t31\t2\n",
];

fn main() {
    let seed: u64 = std::env::var("KERRAIN_MUTATION_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20_261_216);
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data");
    let mut seeds: Vec<(&str, &str, Vec<u8>, usize)> = Vec::new();
    for (name, ext, cases) in [
        ("seed-f1.las", "las", 4000),
        ("seed-f1.laz", "laz", 3000),
        ("seed-f6.laz", "laz", 3000),
        ("seed-copc.copc.laz", "copc.laz", 3000),
        ("seed-zstd.mcap", "mcap", 4000),
        ("seed-lz4.mcap", "mcap", 2000),
    ] {
        let bytes = std::fs::read(data.join(name)).expect("a seed in tests/data");
        seeds.push((name, ext, bytes, cases));
    }
    for (k, t) in TEXT_SEEDS.iter().enumerate() {
        let name = ["text-0", "text-1", "text-2", "text-3"][k];
        seeds.push((name, "csv", t.as_bytes().to_vec(), 1000));
    }
    let dir: PathBuf =
        std::env::temp_dir().join(format!("kerrain-mutation-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let panics: &'static Mutex<Vec<String>> = Box::leak(Box::new(Mutex::new(Vec::new())));
    std::panic::set_hook(Box::new(move |info| {
        panics
            .lock()
            .unwrap()
            .push(format!("case {}: {info}", CASE.load(Ordering::Relaxed)));
    }));
    let start = Instant::now();
    let mut rng = Rng(seed);
    let (mut total, mut ok, mut clean, mut unclear) = (0usize, 0usize, 0usize, Vec::new());
    let mut per_format = std::collections::BTreeMap::new();
    let to_map = McapOptions {
        target_frame: Some("map".into()),
        ..McapOptions::default()
    };
    for (name, ext, bytes, cases) in &seeds {
        let path = dir.join(format!("case.{ext}"));
        for _ in 0..*cases {
            let case = mutate(bytes, &mut rng, *ext == "csv");
            std::fs::write(&path, &case).unwrap();
            let options = if *ext == "mcap" && rng.below(2) == 0 {
                to_map.clone()
            } else {
                McapOptions::default()
            };
            CASE.store(total, Ordering::Relaxed);
            let outcome = std::panic::catch_unwind(|| read(&path, &options));
            CASE.store(usize::MAX, Ordering::Relaxed);
            match outcome {
                Ok(Ok(_)) => ok += 1,
                Ok(Err(msg)) => {
                    if msg.contains('\n') || !msg.starts_with(&path.display().to_string()) {
                        unclear.push(format!("case {total} ({name}): {msg:?}"));
                    } else {
                        clean += 1;
                    }
                }
                Err(_) => {
                    let keep = dir.join(format!("panic-{total}.{ext}"));
                    let _ = std::fs::write(&keep, &case);
                }
            }
            *per_format.entry(*ext).or_insert(0usize) += 1;
            total += 1;
        }
    }
    let secs = start.elapsed().as_secs_f64();
    let panics = panics.lock().unwrap().clone();
    let formats: Vec<String> = per_format.iter().map(|(k, v)| format!("{k} {v}")).collect();
    println!(
        "mutation: {total} cases ({}; seed {seed}): {clean} clean errors, {ok} Ok, {} panics, {} unclear errors, 0 over the allocation bound (one allocation <= {} MiB, live <= {} MiB; largest {:.1} MiB), {secs:.1} s",
        formats.join(", "),
        panics.len(),
        unclear.len(),
        ALLOC_MAX >> 20,
        LIVE_MAX >> 20,
        LARGEST.load(Ordering::Relaxed) as f64 / (1 << 20) as f64,
    );
    for p in panics.iter().take(10) {
        println!("  panic: {p}");
    }
    for u in unclear.iter().take(10) {
        println!("  unclear: {u}");
    }
    let failed = !panics.is_empty() || !unclear.is_empty() || total < CASES_MIN;
    if !failed {
        let _ = std::fs::remove_dir_all(&dir);
    } else {
        println!("  failing cases kept in {}", dir.display());
        std::process::exit(1);
    }
}
