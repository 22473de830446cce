//! The gate's hot path allocates nothing per window once warm (a counting allocator).

use adp_core::Gate;

#[global_allocator]
static GLOBAL: adp_testkit::alloc::Counting = adp_testkit::alloc::Counting;

fn chunk(i: usize) -> Vec<f64> {
    (0..56)
        .map(|j| ((i * 56 + j) as f64 * 0.37).sin() * 0.02)
        .collect()
}

#[test]
fn windows_allocate_nothing_once_warm() {
    let chunks: Vec<Vec<f64>> = (0..64).map(chunk).collect();
    for preset in ["paper", "official", "official-avg"] {
        for net in [false, true] {
            let mut cfg = adp_core::GateConfig::preset(preset).unwrap();
            if net {
                cfg.distance = adp_core::motion::Distance::Net;
            }
            cfg.min_step = 0.001;
            let mut g = Gate::new(cfg).unwrap().with_history(8);
            // Warm up: buffers grow to their working size.
            for c in &chunks[..16] {
                g.step(c).unwrap();
            }
            let before = adp_testkit::alloc::allocations();
            for c in &chunks[16..] {
                g.step(c).unwrap();
            }
            let after = adp_testkit::alloc::allocations();
            assert_eq!(
                after - before,
                0,
                "{preset} net={net}: commanded windows allocated"
            );

            let mut g = Gate::new(g.config().clone()).unwrap().with_history(8);
            let mut p = [0.0f64; 3];
            g.observe(p, Some([0.0, 0.0, 0.0, 1.0])).unwrap();
            let mut observe_window = |g: &mut Gate, c: &[f64]| {
                for s in c.chunks_exact(7) {
                    for k in 0..3 {
                        p[k] += s[k];
                    }
                    g.observe(p, Some([0.0, 0.0, 0.0, 1.0])).unwrap();
                }
                g.close_window();
            };
            for c in &chunks[..16] {
                observe_window(&mut g, c);
            }
            let before = adp_testkit::alloc::allocations();
            for c in &chunks[16..] {
                observe_window(&mut g, c);
            }
            let after = adp_testkit::alloc::allocations();
            assert_eq!(
                after - before,
                0,
                "{preset} net={net}: observed windows allocated"
            );
        }
    }
}
