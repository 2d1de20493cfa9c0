//! The timing model against the seed paper's calibration points, and the virtual clock of
//! the board against expectations computed from the model's formulas.

mod common;

use common::*;
use progrape_driver::bus::Device;
use progrape_iface::{self as regs, DmaStatus, PipeStatus, Reg};
use progrape_mock::{MockBoard, MockConfig, MockError, TimingModel, fit_transfer, run_cycles};

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * b.abs().max(f64::MIN_POSITIVE)
}

#[test]
fn dma_model_goes_through_the_seed_points() {
    let t = TimingModel::seed();
    // The seed: 400 MB/s at 64 KiB, 110 MB/s at 512 B.
    assert!(
        close(t.dma_rate(65536), 400e6, 1e-12),
        "{}",
        t.dma_rate(65536)
    );
    assert!(close(t.dma_rate(512), 110e6, 1e-12), "{}", t.dma_rate(512));
    // The line through them, computed here from the two points directly.
    let rate = (65536.0 - 512.0) / (65536.0 / 400e6 - 512.0 / 110e6);
    let t0 = 512.0 / 110e6 - 512.0 / rate;
    assert!(close(t.dma_bytes_per_s, rate, 1e-12));
    assert!(close(t.dma_setup_s, t0, 1e-9));
    // The figures docs/bioler3-interface.md quotes: 408.5 MB/s and 3.40 us.
    assert!(
        (t.dma_bytes_per_s / 1e6 - 408.5).abs() < 0.05,
        "{}",
        t.dma_bytes_per_s
    );
    assert!(
        (t.dma_setup_s * 1e6 - 3.40).abs() < 0.005,
        "{}",
        t.dma_setup_s
    );
    // And the driver's own fit of the same points.
    let (s, r) = regs::timing::dma_model();
    assert!(close(t.dma_setup_s, s, 1e-9) && close(t.dma_bytes_per_s, r, 1e-12));
    // Below the bus peak, above the 64 KiB figure.
    assert!(t.dma_bytes_per_s < 533e6 && t.dma_bytes_per_s > 400e6);
    // PIO by access width: the overhead per transaction is calibrated so that a 64-byte
    // (write-combined) transaction gives the seed's 220 MB/s at the bus peak.
    assert_eq!(t.pio_bytes_per_s, 533e6);
    assert_eq!(t.pio_access_bytes, 8);
    assert!(
        (t.pio_transaction_s * 1e9 - 170.8).abs() < 0.05,
        "{}",
        t.pio_transaction_s
    );
    assert!((t.pio_rate_at(64) / 1e6 - 220.0).abs() < 1e-6);
    assert!(
        (t.pio_rate_at(8) / 1e6 - 43.0).abs() < 0.05,
        "{}",
        t.pio_rate_at(8)
    );
    assert!(
        (t.pio_rate_at(4) / 1e6 - 22.4).abs() < 0.05,
        "{}",
        t.pio_rate_at(4)
    );
    assert_eq!(t.pio_setup_s, 0.0);
    assert_eq!(t.clock_khz(), 133_333);
    assert!(t.validate().is_ok());
}

#[test]
fn the_documented_gravity_example() {
    // docs/bioler3-interface.md, section 8: gravity at N = 16 000, 64 i-particles.
    let t = TimingModel::seed();
    let block = regs::dma_block_len(64 * 3);
    assert_eq!(block, 1568);
    assert!((t.dma_seconds(block) * 1e6 - 7.2).abs() < 0.05);
    // By 64-bit stores (the VFIO backend): 23.8 us of i-registers, 5.95 ms of j.
    assert!((t.pio_seconds(64 * 16) * 1e6 - 23.8).abs() < 0.05);
    assert!((t.pio_seconds(16_000 * 16) * 1e3 - 5.95).abs() < 0.01);
    // Write-combined (64-byte transactions): the seed's rate, 4.7 us and 1.16 ms.
    assert!((t.pio_seconds_at(64 * 16, 64) * 1e6 - 4.7).abs() < 0.05);
    assert!((t.pio_seconds_at(16_000 * 16, 64) * 1e3 - 1.16).abs() < 0.01);
    // A register write: one 32-bit transaction.
    assert!(
        (t.pio_seconds_at(4, 4) * 1e9 - 178.3).abs() < 0.1,
        "{}",
        t.pio_seconds_at(4, 4)
    );
    assert!((t.run_seconds(run_cycles(16_000, 1, 0)) * 1e6 - 120.0).abs() < 0.1);
}

#[test]
fn fits_and_validation_refuse_nonsense() {
    let bad = |r: Result<(f64, f64), MockError>| matches!(r, Err(MockError::BadTiming { .. }));
    assert!(bad(fit_transfer((512.0, 110e6), (512.0, 400e6))));
    assert!(bad(fit_transfer((512.0, 0.0), (65536.0, 400e6))));
    assert!(bad(fit_transfer((512.0, f64::NAN), (65536.0, 400e6))));
    // A larger transfer that takes less time.
    assert!(bad(fit_transfer((512.0, 1e6), (65536.0, 1e9))));
    // A negative fixed cost: the small transfer is relatively faster.
    assert!(bad(fit_transfer((512.0, 400e6), (65536.0, 110e6))));
    let (t0, r) = fit_transfer((1000.0, 1e6), (3000.0, 1.5e6)).expect("fit");
    // t(1000) = 1 ms, t(3000) = 2 ms: rate 2 MB/s, t0 0.5 ms.
    assert!(close(r, 2e6, 1e-12) && close(t0, 0.5e-3, 1e-12));
    for t in [
        TimingModel {
            dma_bytes_per_s: 600e6,
            ..TimingModel::seed()
        },
        TimingModel {
            pio_setup_s: -1.0,
            ..TimingModel::seed()
        },
        TimingModel {
            pipe_clock_hz: 0.0,
            ..TimingModel::seed()
        },
        TimingModel {
            pio_bytes_per_s: f64::INFINITY,
            ..TimingModel::seed()
        },
    ] {
        assert!(t.validate().is_err(), "{t:?}");
        let cfg = MockConfig {
            timing: t,
            ..MockConfig::default()
        };
        let made = MockBoard::new(cfg, |_| Box::new(SumTestEngine::default()));
        assert!(matches!(made, Err(MockError::BadTiming { .. })));
    }
}

#[test]
fn the_clock_of_a_whole_cycle() {
    let timing = TimingModel {
        pio_setup_s: 0.5e-6,
        pipe_clock_hz: 66.6e6,
        ..TimingModel::seed()
    };
    let cfg = MockConfig {
        timing,
        ..MockConfig::default()
    };
    let b = board(cfg);
    let dev: &dyn Device = &b;
    assert_eq!(r(dev, Reg::CLOCK_KHZ), 66_600);
    assert_eq!(b.elapsed_seconds(), 0.0);
    // One PIO call: its fixed cost, one transaction per store of `access` bytes, the data.
    let pio = |bytes: f64, access: f64| {
        timing.pio_setup_s
            + (bytes / access).ceil() * timing.pio_transaction_s
            + bytes / timing.pio_bytes_per_s
    };
    let d = TestDesign::small();
    // Reads cost nothing.
    for _ in 0..10 {
        r(dev, Reg::ID);
    }
    assert_eq!(b.elapsed_seconds(), 0.0);
    // Configuration: PROG on 4 chips, then the image word by word to CFG_DATA_ALL.
    let image = configure(dev, None, &d.payload());
    let mut t = 4.0 * pio(4.0, 4.0) + (image / 4) as f64 * pio(4.0, 4.0);
    assert!(
        close(b.elapsed_seconds(), t, 1e-12),
        "{} vs {t}",
        b.elapsed_seconds()
    );
    // j-memory: one packed burst of 40 x 3 words, then NJ_ALL.
    let js = particles(5, 40, d.jwords as usize);
    write_j(dev, &js);
    t += pio(40.0 * 12.0, 8.0) + pio(4.0, 4.0);
    assert!(close(b.elapsed_seconds(), t, 1e-12));
    // i-registers: 8 slots of 2 words on chip 0, one packed burst, then NI.
    write_i(dev, 0, &particles(9, 8, 2));
    t += pio(64.0, 8.0) + pio(4.0, 4.0);
    assert!(close(b.elapsed_seconds(), t, 1e-12));
    // The run: 40 j x 2 virtual pipelines + 40 clocks of latency, at 66.6 MHz.
    assert_eq!(run(dev), PipeStatus::DONE);
    t += pio(4.0, 4.0) + (40.0 * 2.0 + 40.0) / 66.6e6;
    assert!(close(b.elapsed_seconds(), t, 1e-12));
    // The DMA of 8 x 3 words: five register writes, then t0 + bytes / rate.
    let buf = dev.alloc_dma(4096).expect("buffer");
    assert_eq!(start_dma(dev, buf.as_ref(), 1), DmaStatus::DONE);
    let block = regs::dma_block_len(24) as f64;
    t += 5.0 * pio(4.0, 4.0) + timing.dma_setup_s + block / timing.dma_bytes_per_s;
    assert!(close(b.elapsed_seconds(), t, 1e-12));
    // Duration keeps whole nanoseconds.
    assert!(
        (b.elapsed().as_secs_f64() - t).abs() <= 1e-9,
        "{:?} vs {t}",
        b.elapsed()
    );
    let s = b.stats();
    assert_eq!(s.dma_bytes, block as u64);
    assert_eq!(s.runs, 1);
    assert!(buf.size() >= block as usize);
}
