//! CPU time so far, in seconds, of a process, of this process and of this thread: the latency
//! benchmarks' CPU per read (`bench_latency`, `bench_latency_floor`, `line_client`).

/// User + system CPU time of process `pid` (from /proc, in clock ticks).
pub fn proc_cpu_s(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command name (which is in parentheses and may hold spaces).
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split(' ').collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    Some(ticks / hz)
}

fn rusage_s(who: libc::c_int) -> f64 {
    // SAFETY: getrusage fills the struct given.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(who, &mut ru) };
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(ru.ru_utime) + tv(ru.ru_stime)
}

/// This process (all its threads).
#[allow(dead_code)] // bench_latency_floor counts its relay only
pub fn self_cpu_s() -> f64 {
    rusage_s(libc::RUSAGE_SELF)
}

/// The calling thread (what a polling client or a burner spent spinning, to leave out).
pub fn thread_cpu_s() -> f64 {
    rusage_s(libc::RUSAGE_THREAD)
}
