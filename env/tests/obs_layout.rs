//! `ObsLayout::LaneBlocks`: the observations of `BatchEnv::step_in` and `reset_streams_in` in the
//! kernel's lane blocks are the row-major ones moved, value for value, for every preset that has
//! the layout, in both precisions, across autoresets and for batches that fill several chunks
//! and leave the last block partly empty.

use halfcar_env::batch::{obs_len, ObsLayout, LANES};
use halfcar_env::params::{ObservationPreset, Precision};
use halfcar_env::{BatchEnv, Config};
use halfcar_protocol::{EnvError, StepBuffers};

#[test]
fn lane_blocks_hold_the_row_major_values() {
    for preset in [ObservationPreset::Paper, ObservationPreset::Sensors, ObservationPreset::Full] {
        for precision in [Precision::F32, Precision::F64] {
            // 300 cars: two chunks of the parallel step, the last block 44 of 64 lanes
            for n in [1usize, 64, 300] {
                let mut c = Config { observation: preset, ..Default::default() };
                c.sim.precision = precision;
                // short episodes: autoresets within the run
                c.sim.duration = 0.3;
                c.sim.warmup = 0.0;
                let mut rows_env = BatchEnv::new(c.clone(), n).unwrap();
                let mut blocks_env = BatchEnv::new(c, n).unwrap();
                let od = halfcar_protocol::VecEnv::spec(&rows_env).obs_dim;
                let mut rows = vec![0f32; n * od];
                let mut blocks = vec![f32::NAN; obs_len(ObsLayout::LaneBlocks, n, od)];
                let road = |car: usize| (car % 5) as u64;
                rows_env.reset_streams(9, &road, &mut rows).unwrap();
                blocks_env.reset_streams_in(ObsLayout::LaneBlocks, 9, &road, &mut blocks).unwrap();
                let (mut r1, mut te1, mut tr1) = (vec![0f32; n], vec![0u8; n], vec![0u8; n]);
                let (mut r2, mut te2, mut tr2) = (vec![0f32; n], vec![0u8; n], vec![0u8; n]);
                let mut ended = 0;
                for step in 0..400 {
                    for car in 0..n {
                        for ch in 0..od {
                            let (a, b) = (rows[car * od + ch], blocks[(car / LANES * od + ch) * LANES + car % LANES]);
                            assert_eq!(
                                a.to_bits(),
                                b.to_bits(),
                                "{preset:?} {precision:?} n={n} step {step} car {car} ch {ch}"
                            );
                        }
                    }
                    let act: Vec<f32> = (0..n * 2).map(|i| ((i * 7 + step) as f32 * 0.37).sin()).collect();
                    let out =
                        StepBuffers { obs: &mut rows, rewards: &mut r1, terminated: &mut te1, truncated: &mut tr1 };
                    halfcar_protocol::VecEnv::step(&mut rows_env, &act, out).unwrap();
                    let out =
                        StepBuffers { obs: &mut blocks, rewards: &mut r2, terminated: &mut te2, truncated: &mut tr2 };
                    blocks_env.step_in(ObsLayout::LaneBlocks, &act, out).unwrap();
                    assert_eq!((&r1, &te1, &tr1), (&r2, &te2, &tr2), "{preset:?} {precision:?} n={n} step {step}");
                    ended += tr1.iter().filter(|&&t| t != 0).count();
                }
                assert!(ended >= n, "every car's episode ended at least once ({ended} ends)");
            }
        }
    }
}

#[test]
fn lane_blocks_refuse_presets_without_them_and_wrong_lengths() {
    let mut c = Config { observation: ObservationPreset::Preview, ..Default::default() };
    c.road.rear = halfcar_env::params::RearRoad::Delayed;
    let mut env = BatchEnv::new(c, 3).unwrap();
    let od = halfcar_protocol::VecEnv::spec(&env).obs_dim;
    let mut obs = vec![0f32; obs_len(ObsLayout::LaneBlocks, 3, od)];
    let err = env.reset_streams_in(ObsLayout::LaneBlocks, 1, &|c| c as u64, &mut obs).unwrap_err();
    assert!(err.to_string().contains("no lane-block layout"), "{err}");

    let mut env = BatchEnv::new(Config::default(), 3).unwrap();
    let mut obs = vec![0f32; 3 * 9];
    match env.reset_streams_in(ObsLayout::LaneBlocks, 1, &|c| c as u64, &mut obs) {
        Err(EnvError::WrongLength { what: "obs", expected, got: 27 }) => assert_eq!(expected, LANES * 9),
        other => panic!("{other:?}"),
    }
}
