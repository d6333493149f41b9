use super::net::{bce, Arch, Input, Net};
use super::train::{roc_auc, train, Model, ModelError, TrainParams};
use super::*;
use rand::{Rng, SeedableRng};

const TINY: Arch = Arch {
    input: [9, 8],
    downsample: 1,
    filters: 3,
    dense: 5,
};

fn random_input(rng: &mut impl Rng, arch: &Arch) -> (Vec<f32>, [f32; 2]) {
    let n = arch.input[0] * arch.input[1];
    (
        (0..n).map(|_| rng.random_range(0.0..1.0)).collect(),
        [rng.random_range(0.0..1.0), rng.random_range(0.0..1.0)],
    )
}

#[test]
fn every_gradient_matches_finite_differences() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let mut net = Net::new(TINY, 3);
    // Biases away from zero so every path carries gradient.
    for w in net.weights.iter_mut() {
        *w += rng.random_range(-0.1..0.1);
    }
    let samples: Vec<(Vec<f32>, [f32; 2], f32)> = (0..3)
        .map(|k| {
            let (i, a) = random_input(&mut rng, &TINY);
            (i, a, (k % 2) as f32)
        })
        .collect();
    let batch: Vec<(Input, f32)> = samples
        .iter()
        .map(|(i, a, y)| {
            (
                Input {
                    image: i,
                    attitude: *a,
                },
                *y,
            )
        })
        .collect();
    let (_, _, grad) = net.gradient(&batch);
    let loss = |net: &Net| -> f64 {
        batch
            .iter()
            .map(|(x, y)| bce(net.logit(x), *y) as f64)
            .sum::<f64>()
            / batch.len() as f64
    };
    let mut checked = 0;
    for (k, &g) in grad.iter().enumerate() {
        let eps = 1e-3f32;
        let mut plus = net.clone();
        plus.weights[k] += eps;
        let mut minus = net.clone();
        minus.weights[k] -= eps;
        let numeric = (loss(&plus) - loss(&minus)) / (2.0 * eps as f64);
        let analytic = g as f64;
        let tol = 2e-3 + 0.05 * numeric.abs().max(analytic.abs());
        assert!(
            (numeric - analytic).abs() < tol,
            "weight {k} of {}: analytic {analytic}, numeric {numeric}",
            net.weights.len()
        );
        checked += 1;
    }
    assert_eq!(checked, TINY.params());
    assert!(grad.iter().filter(|g| g.abs() > 1e-6).count() > TINY.params() / 2);
}

#[test]
fn the_seed_network_has_the_seed_shape() {
    // 64 x 48 -> conv 63 x 47 -> pool 31 x 23 -> conv 30 x 22 -> pool 15 x 11, 32 filters:
    // 5,280 features + roll and pitch into 256, 256, 1.
    let flat = 32 * 15 * 11 + 2;
    let expect = 32 * 4 + 32 + 32 * 32 * 4 + 32 + flat * 256 + 256 + 256 * 256 + 256 + 256 + 1;
    assert_eq!(Arch::SEED.params(), expect);
    assert!(Arch::HALF.params() * 3 < expect);
}

/// Images of a "wall": the traversable ones are brighter (farther) in the top half.
fn synthetic(n: usize, seed: u64) -> Dataset {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let samples = (0..n)
        .map(|k| {
            let traversable = k % 2 == 0;
            let far = if traversable { 3500.0 } else { 900.0 };
            let depth_mm = (0..64 * 48)
                .map(|p| {
                    let row = p / 64;
                    let base = if row < 24 { far } else { 1200.0 };
                    (base + rng.random_range(-400.0..400.0)) as u16
                })
                .collect();
            Sample {
                traversable,
                roll: rng.random_range(-0.2..0.2),
                pitch: rng.random_range(-0.2..0.2),
                depth_mm,
            }
        })
        .collect();
    Dataset {
        width: 64,
        height: 48,
        samples,
        source: serde_json::json!({"synthetic": seed}),
    }
}

#[test]
fn training_learns_a_separable_problem_and_is_repeatable() {
    let data = synthetic(120, 1);
    let params = TrainParams {
        arch: Arch {
            input: [32, 24],
            downsample: 2,
            filters: 4,
            dense: 16,
        },
        max_epochs: 8,
        patience: 3,
        batch: 16,
        ..TrainParams::default()
    };
    let mut seen = 0;
    let model = train(&data, None, params, |_, _| seen += 1).unwrap();
    assert!(seen >= 1);
    let held_out = synthetic(60, 2);
    let e = train::evaluate(&model, &held_out).unwrap();
    assert!(e.accuracy > 0.9, "{e:?}");
    assert!(e.roc_auc > 0.95, "{e:?}");
    assert_eq!(e.samples, 60);
    let again = train(&data, None, params, |_, _| {}).unwrap();
    assert_eq!(
        again.net.weights, model.net.weights,
        "same seed, same weights"
    );
    let report = model.report.as_ref().unwrap();
    assert!(report.best_epoch >= 1 && report.best_epoch <= report.epochs.len());
    let svg = train::learning_curve_svg(report);
    assert!(svg.starts_with("<svg") && svg.contains("validation") && svg.ends_with("</svg>"));
}

#[test]
fn a_dataset_and_a_model_round_trip_through_their_files() {
    let data = synthetic(5, 3);
    let back = Dataset::decode(&data.encode()).unwrap();
    assert_eq!(back, data);
    let model = Model {
        net: Net::new(Arch::HALF, 9),
        threshold: 0.5,
        report: None,
    };
    let bytes = model.encode();
    let back = Model::decode(&bytes).unwrap();
    assert_eq!(back, model);
    let s = &data.samples[0];
    let p = back.probability(64, 48, &s.depth_mm, 0.1, -0.1).unwrap();
    assert!((0.0..=1.0).contains(&p));
    assert!(back
        .probability(32, 24, &s.depth_mm[..768], 0.0, 0.0)
        .is_none());
}

#[test]
fn broken_files_are_refused_with_the_reason() {
    assert!(matches!(
        Dataset::decode(b"hello"),
        Err(data::DataError::Magic)
    ));
    let data = synthetic(4, 3);
    let bytes = data.encode();
    let err = Dataset::decode(&bytes[..bytes.len() - 10]).unwrap_err();
    assert!(err.to_string().contains("3 of 4"), "{err}");
    let model = Model {
        net: Net::new(Arch::HALF, 9),
        threshold: 0.5,
        report: None,
    };
    let bytes = model.encode();
    let err = Model::decode(&bytes[..bytes.len() - 4]).unwrap_err();
    assert!(matches!(err, ModelError::Weights { .. }), "{err}");
    let bad_arch = {
        let mut h = b"TSNN1\n".to_vec();
        h.extend(br#"{"arch":{"input":[64,48],"downsample":2,"filters":32,"dense":256},"threshold":0.5,"params":1,"depth_clip_m":4.0,"attitude_clip_deg":40.0}"#);
        h.push(b'\n');
        h
    };
    assert!(matches!(Model::decode(&bad_arch), Err(ModelError::Arch(_))));
}

#[test]
fn auc_counts_ties_half_and_orders_correctly() {
    assert_eq!(roc_auc(&[0.1, 0.9], &[false, true]), 1.0);
    assert_eq!(roc_auc(&[0.9, 0.1], &[false, true]), 0.0);
    assert_eq!(roc_auc(&[0.5, 0.5], &[false, true]), 0.5);
    assert!(roc_auc(&[0.5], &[true]).is_nan());
}

#[test]
fn inputs_are_normalised_as_the_seed_did() {
    let mut img = vec![2000u16; 64 * 48];
    img[0] = 0;
    img[1] = 9000;
    let e = encode_image(&Arch::SEED, 64, 48, &img).unwrap();
    assert_eq!(e[0], 0.0);
    assert_eq!(e[1], 1.0);
    assert_eq!(e[2], 0.5);
    let half = encode_image(&Arch::HALF, 64, 48, &img).unwrap();
    assert_eq!(half.len(), 32 * 24);
    assert_eq!(half[0], (0.0 + 1.0 + 0.5 + 0.5) / 4.0);
    assert_eq!(encode_attitude(0.0, 1.0), [0.5, 1.0]);
    assert_eq!(encode_attitude(-(40f64).to_radians(), 0.0)[0], 0.0);
    assert!(encode_image(&Arch::SEED, 32, 24, &img[..768]).is_none());
}
