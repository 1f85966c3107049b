//! Layer buffers recycled per thread. A frame allocates ~100 buffers of the same sizes every
//! frame; fresh ones come zeroed (a memset each, 6 % of a frame in `perf`), though every
//! kernel overwrites its output whole. A recycled buffer keeps stale values instead.
//!
//! A buffer is zeroed once, over its whole capacity, when it is allocated or grown; after
//! that a `take` shorter or longer than the buffer's last use only moves its length (zeroing
//! the difference cost another 5 % of a frame, since buffers move between layers of every size).

use std::cell::RefCell;

/// Buffers kept per thread, at most: a frame's live set is a handful.
const KEEP: usize = 16;

thread_local! {
    static FREE: RefCell<Vec<Vec<f32>>> = const { RefCell::new(Vec::new()) };
}

/// A buffer of `n` values, not zeroed: its contents are stale values of an earlier layer (or
/// zeros), for a caller that writes all of it before reading.
pub fn take(n: usize) -> Vec<f32> {
    let found = FREE.with(|f| {
        let mut f = f.borrow_mut();
        // The smallest buffer big enough, else the biggest (it grows once).
        let i = f
            .iter()
            .enumerate()
            .filter(|(_, v)| v.capacity() >= n)
            .min_by_key(|(_, v)| v.capacity())
            .or_else(|| f.iter().enumerate().max_by_key(|(_, v)| v.capacity()))
            .map(|(i, _)| i);
        i.map(|i| f.swap_remove(i))
    });
    let mut v = found.unwrap_or_default();
    if v.capacity() < n {
        v.resize(n, 0.0);
        v.resize(v.capacity(), 0.0);
    }
    // SAFETY: `n <= capacity`, and every value up to the capacity was initialised: this
    // module's buffers are zeroed to their capacity when allocated or grown (just above), and
    // only buffers from `take` come back through `give` (the module is private to the engine,
    // whose callers write f32 values only).
    unsafe { v.set_len(n) };
    v
}

/// Returns a buffer for a later [`take`]: only buffers that came from `take`, which relies on
/// every value up to a buffer's capacity having been written.
pub fn give(v: Vec<f32>) {
    FREE.with(|f| {
        let mut f = f.borrow_mut();
        if f.len() < KEEP {
            f.push(v);
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_buffer_comes_back_at_the_asked_length() {
        let mut a = take(100);
        a.iter_mut().for_each(|v| *v = 1.0);
        give(a);
        let b = take(40);
        assert_eq!(b.len(), 40);
        give(b);
        let c = take(1000);
        assert_eq!(c.len(), 1000);
    }
}
