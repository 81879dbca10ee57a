//! A fixed amount of bank work for profilers (callgrind's instruction counts are repeatable on a
//! shared machine where times are not): `reps` fresh banks of n_f hypotheses, each fed the first
//! `reads` reads of a target going 4 -> 28 cm (all hypotheses live: the worst case).
//!
//! `valgrind --tool=callgrind target/release/examples/bench_profile_bank [ukf|ekf|ukf-ref|ekf-ref] [N_F [READS [REPS]]]`
//! (`-ref`: the reference filters one by one, the bank before `filter::soa`).

use m6e_track::filter::{BankParams, Ekf, Filter, HypothesisBank, Read, ReferenceOnly, Ukf};
use m6e_track::model::{Model, ModelParams};
use std::hint::black_box;

fn run<F: Filter>(model: &Model, p: &BankParams, rs: &[Read], reps: usize) {
    for _ in 0..reps {
        let mut bank = HypothesisBank::<F>::new(model.clone(), p.clone()).unwrap();
        for r in rs {
            let _ = black_box(bank.step(black_box(r)));
        }
    }
}

fn main() {
    let mut args = std::env::args().skip(1);
    let kind = args.next().unwrap_or_else(|| "ukf".into());
    let n_f: usize = args.next().map_or(200, |s| s.parse().expect("N_F"));
    let reads: usize = args.next().map_or(5, |s| s.parse().expect("READS"));
    let reps: usize = args.next().map_or(100, |s| s.parse().expect("REPS"));
    let model = Model::new(ModelParams::default()).unwrap();
    let chans = [865_700, 866_300, 866_900, 867_500];
    let rs: Vec<Read> = (0..reads)
        .map(|i| {
            let t = i as f64 / 170.0;
            let z = model.predict(0.04 + 0.02 * t, chans[i % 4]);
            Read {
                t_s: t,
                rssi_dbm: z.rssi_dbm.round(),
                phase_deg: z.phase_rad.to_degrees().round() % 180.0,
                freq_khz: chans[i % 4],
            }
        })
        .collect();
    let p = BankParams {
        hypotheses: n_f,
        ..BankParams::default()
    };
    match kind.as_str() {
        "ukf" => run::<Ukf>(&model, &p, &rs, reps),
        "ekf" => run::<Ekf>(&model, &p, &rs, reps),
        "ukf-ref" => run::<ReferenceOnly<Ukf>>(&model, &p, &rs, reps),
        "ekf-ref" => run::<ReferenceOnly<Ekf>>(&model, &p, &rs, reps),
        k => panic!("unknown kind {k}: ukf, ekf, ukf-ref or ekf-ref"),
    }
}
