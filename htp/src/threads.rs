//! Where this crate's fused kernels ([`crate::attention`], [`crate::linear`]) run: spread over
//! rayon's threads (the default), or all on the calling thread inside [`on_calling_thread`].
//!
//! Why: a data-parallel training step already runs one shard per core on threads of its own.
//! There, handing each product and each attention call to rayon's pool only parks the shard's
//! thread and wakes a worker (measured: 4–6 % of a 30 × 4 training step in the scheduler).

use std::cell::Cell;

thread_local! {
    static CALLING_THREAD_ONLY: Cell<bool> = const { Cell::new(false) };
}

/// Runs `f` with this thread's fused kernels kept on this thread (restored afterwards, also
/// when `f` panics).
pub fn on_calling_thread<R>(f: impl FnOnce() -> R) -> R {
    struct Restore(bool);
    impl Drop for Restore {
        fn drop(&mut self) {
            CALLING_THREAD_ONLY.with(|c| c.set(self.0));
        }
    }
    let _restore = Restore(CALLING_THREAD_ONLY.with(|c| c.replace(true)));
    f()
}

/// Whether a fused kernel called now may spread its work over rayon's threads.
pub fn may_spread() -> bool {
    !CALLING_THREAD_ONLY.with(Cell::get)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scope_holds_on_its_thread_only_and_ends_with_it() {
        assert!(may_spread());
        on_calling_thread(|| {
            assert!(!may_spread());
            assert!(std::thread::spawn(may_spread).join().expect("thread"), "another thread is not in the scope");
            on_calling_thread(|| assert!(!may_spread()));
            assert!(!may_spread(), "a nested scope restores the outer one");
        });
        assert!(may_spread());
        let _ = std::panic::catch_unwind(|| on_calling_thread(|| panic!("inside")));
        assert!(may_spread(), "a panic inside still ends the scope");
    }
}
