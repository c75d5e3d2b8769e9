//! A warm NCC search allocates nothing, by either way of computing the cross
//! term: counted by a global allocator that counts, per thread, the
//! allocations made while a thread has counting switched on.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use chameleon::vision::image::GreyImage;
use chameleon::vision::ncc::{CrossTerm, NccScratch, Template};
use chameleon::vision::tracker::best_of_refined;

struct Counting;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

// SAFETY: every call is forwarded to the system allocator unchanged; the
// counters are thread-local cells with const initialisers (no allocation).
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: the caller's contract is passed on.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: the caller's contract is passed on.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: the caller's contract is passed on.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: the caller's contract is passed on.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

fn count() {
    // try_with: a thread being torn down has no cells any more.
    let on = COUNTING.try_with(Cell::get).unwrap_or(false);
    if on {
        let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Allocations made by `f` on this thread.
fn allocations_of(f: impl FnOnce()) -> usize {
    ALLOCATIONS.with(|n| n.set(0));
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    ALLOCATIONS.with(Cell::get)
}

#[test]
fn a_warm_search_allocates_nothing_by_either_cross_term() {
    let (w, h) = (320, 240);
    let pixels: Vec<u8> = (0..w * h)
        .map(|k| ((k * 7919 + (k / w) * 31) % 251) as u8)
        .collect();
    let image = GreyImage::new(w, h, &pixels).unwrap();
    let template = Template::cut(image, [160.0, 120.0], 32, 32).unwrap();
    let positions = template.valid_positions(&image.bounds()).unwrap();
    for cross_term in [CrossTerm::Kernel, CrossTerm::Fft] {
        let mut scratch = NccScratch::with_cross_term(cross_term);
        // The cold search grows the buffers (and makes the plans).
        let cold = allocations_of(|| {
            assert!(scratch.score_map(image, &template, positions).is_some());
        });
        assert!(cold > 0, "{cross_term:?}: the counter counts");
        let warm = allocations_of(|| {
            for _ in 0..3 {
                let map = scratch.score_map(image, &template, positions).unwrap();
                assert!(map.peak().is_some());
            }
        });
        assert_eq!(warm, 0, "{cross_term:?}");
    }
}

/// The same for the sub-pixel refinement `vision match` adds: once its
/// template's data are made (the first call), a refinement allocates nothing.
#[test]
fn a_warm_sub_pixel_refinement_allocates_nothing() {
    let (w, h) = (96, 96);
    let pixels: Vec<u8> = (0..w * h)
        .map(|k| {
            let (u, v) = ((k % w) as f64, (k / w) as f64);
            (128.0 + 60.0 * (u * 0.3).sin() * (v * 0.2).cos()) as u8
        })
        .collect();
    let image = GreyImage::new(w, h, &pixels).unwrap();
    let template = Template::cut(image, [47.3, 45.6], 32, 32).unwrap();
    let positions = template
        .positions_around(&image.bounds(), [48.0, 45.0], 8.0)
        .unwrap();
    let mut scratch = NccScratch::default();
    let mut refine = || {
        let (map, subpixel) = scratch
            .score_map_and_subpixel(image, &template, positions)
            .unwrap();
        best_of_refined(image, map, &template, subpixel).unwrap()
    };
    let cold = allocations_of(|| {
        refine();
    });
    assert!(cold > 0, "the counter counts");
    let warm = allocations_of(|| {
        for _ in 0..3 {
            let m = refine();
            assert!(
                (m.x_px - 47.3).abs() < 0.05 && (m.y_px - 45.6).abs() < 0.05,
                "{m:?}"
            );
        }
    });
    assert_eq!(warm, 0);
}
