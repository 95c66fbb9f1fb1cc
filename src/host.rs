//! What the host's cores are doing when a run starts: whether other
//! processes already take the cores a thread team would need. The engine's
//! team starts on the caller alone on such a host and tries the team later
//! (docs/performance.md, "The team under contention"). Linux only (procfs);
//! elsewhere nothing is known and the team starts as on an idle host.

use std::time::Duration;

/// Samples taken (the smallest count wins: a short wake-up of a daemon is
/// not a busy core, a CPU-bound process is runnable in every sample).
const SAMPLES: usize = 3;
const SAMPLE_GAP: Duration = Duration::from_millis(2);

/// Runnable threads of other processes now, or `None` where procfs is not
/// readable: the kernel's count of runnable threads (`/proc/loadavg`, the
/// first number of its fourth field) less this process's own runnable ones
/// (`/proc/self/task/*/stat`, state `R`), the smallest of `SAMPLES`.
pub fn others_running() -> Option<usize> {
    (0..SAMPLES)
        .map(|k| {
            if k > 0 {
                std::thread::sleep(SAMPLE_GAP);
            }
            let all = loadavg_running(&std::fs::read_to_string("/proc/loadavg").ok()?)?;
            Some(all.saturating_sub(own_running()?))
        })
        .collect::<Option<Vec<usize>>>()?
        .into_iter()
        .min()
}

/// Whether `threads` threads would share a core with another process:
/// the others' runnable threads and ours exceed the cores this process may
/// use. False with one thread, or when nothing is known.
pub fn busy_for(threads: usize) -> bool {
    if threads <= 1 {
        return false;
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    others_running().is_some_and(|others| others + threads > cores)
}

/// The running count of `/proc/loadavg` ("0.52 0.58 0.59 3/512 12345").
fn loadavg_running(text: &str) -> Option<usize> {
    text.split_whitespace()
        .nth(3)?
        .split('/')
        .next()?
        .parse()
        .ok()
}

/// This process's threads in state `R`.
fn own_running() -> Option<usize> {
    let tasks = std::fs::read_dir("/proc/self/task").ok()?;
    Some(
        tasks
            .filter_map(|t| std::fs::read_to_string(t.ok()?.path().join("stat")).ok())
            .filter(|stat| task_state(stat) == Some('R'))
            .count(),
    )
}

/// The state letter of a `/proc/…/stat` line: the first field after the
/// command name, which is in parentheses and may itself hold ") ".
fn task_state(stat: &str) -> Option<char> {
    stat[stat.rfind(')')? + 1..].trim_start().chars().next()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_running_count_is_the_first_number_of_loadavgs_fourth_field() {
        assert_eq!(loadavg_running("0.52 0.58 0.59 3/512 12345\n"), Some(3));
        assert_eq!(loadavg_running("1.00 1.00 1.00 12/4096 1"), Some(12));
        assert_eq!(loadavg_running("garbage"), None);
        assert_eq!(loadavg_running("0.1 0.2 0.3 x/5 1"), None);
    }

    #[test]
    fn a_task_state_is_read_after_the_last_parenthesis_of_its_name() {
        assert_eq!(task_state("1234 (granflow) R 1 2 3"), Some('R'));
        assert_eq!(task_state("1234 (a) b) S 1 2 3"), Some('S'));
        assert_eq!(task_state("no parenthesis"), None);
    }

    #[test]
    fn one_thread_is_never_busy_and_this_test_reads_its_own_host() {
        assert!(!busy_for(1));
        if std::path::Path::new("/proc/loadavg").exists() {
            // this test's thread is running: it is ours, not another's
            assert!(others_running().is_some());
        }
    }
}
