//! Memory helpers the nodes share.

/// An empty vector with room for `len` elements whose pages the kernel is asked to back with
/// transparent huge pages (Linux, THP in `madvise` mode; a hint: elsewhere, or if refused,
/// ordinary pages). For the large arrays a node streams through every step or builds at start:
/// 4 KB pages cost TLB misses and stop the hardware prefetchers at every page boundary. Fill it
/// before anything else touches it (e.g. `resize`): pages already faulted in stay small.
pub fn huge_page_vec<T>(len: usize) -> Vec<T> {
    let v: Vec<T> = Vec::with_capacity(len);
    #[cfg(target_os = "linux")]
    {
        const HUGE: usize = 2 << 20;
        let p = v.as_ptr() as usize;
        let start = p.next_multiple_of(HUGE);
        let end = (p + len * core::mem::size_of::<T>()) & !(HUGE - 1);
        if end > start
            && let Some(addr) = core::ptr::NonNull::new(start as *mut core::ffi::c_void)
        {
            // SAFETY: [start, end) lies inside the vector's own allocation (capacity `len`), and
            // MADV_HUGEPAGE is advisory: it changes neither the mapping's contents nor its
            // validity. A refusal (no THP support) is harmless and ignored.
            let _ = unsafe {
                nix::sys::mman::madvise(
                    addr,
                    end - start,
                    nix::sys::mman::MmapAdvise::MADV_HUGEPAGE,
                )
            };
        }
    }
    v
}

/// Memory the kernel says it can give without swapping (`MemAvailable` of `/proc/meminfo`), bytes;
/// `None` where that is not known.
pub fn available_bytes() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_available_memory_is_known_on_linux() {
        if cfg!(target_os = "linux") {
            let a = super::available_bytes().unwrap();
            assert!(a > 1 << 20, "{a}");
        }
    }

    #[test]
    fn huge_page_vectors_are_ordinary_vectors() {
        let mut v = super::huge_page_vec::<f64>(3 << 20);
        assert!(v.is_empty() && v.capacity() >= 3 << 20);
        v.resize(3 << 20, 1.5);
        assert!(v.iter().all(|&x| x == 1.5));
        assert!(super::huge_page_vec::<u8>(0).is_empty());
    }
}
