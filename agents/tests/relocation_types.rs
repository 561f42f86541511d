//! SC-Rmax on continuous relocations: one latent type per cell shared by its headings, laws
//! that depend on the heading, wall contacts out of the type likelihood.

use agents::envs::snake::{CellState, SnakeGrid, SnakeTaskConfig};
use agents::envs::standard_normal;
use agents::experiment::adjusted_rand_index;
use agents::learners::{Learner, OutcomeLikelihood, ScRmax, ScRmaxConfig};
use agents::learners::{ScRmaxAuto, ScRmaxAutoConfig};
use agents::model::{Displacement, EnvSpec, Transition};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const K: usize = 4;

/// Mean relocation `(forward, lateral, turn)` of terrain `t` facing `heading` under action
/// `a`: speeds differ by terrain, the turn by action, and terrain 3 is a slope along -y, fast
/// facing down it (heading 3) and slow facing up (heading 1), like carpet sideways.
fn law(t: usize, heading: usize, a: usize) -> [f64; 3] {
    let speed = [0.10, 0.04, 0.16, 0.10][t];
    let downhill = if t == 3 {
        [0.0, -0.05, 0.0, 0.05][heading]
    } else {
        0.0
    };
    let turn = 0.15 * (a % 3) as f64 - 0.15;
    [speed + downhill, 0.01 * turn, turn * (1.0 + t as f64 * 0.1)]
}

/// Samples every state `per_pair` times per action; in the border cells a `wall_share` of
/// them touched the wall and read as no motion at all (as at a real arena's wall). Returns the transitions and the true terrain of every cell.
fn sample(
    spec: &EnvSpec,
    grid: SnakeGrid,
    per_pair: usize,
    wall_share: f64,
    seed: u64,
) -> (Vec<Transition>, Vec<u32>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let terrain: Vec<u32> = (0..grid.nx * grid.ny)
        .map(|_| rng.random_range(0..K as u32))
        .collect();
    let mut out = Vec::new();
    let na = spec.ram.spec().n_actions;
    for s in 0..spec.ram.spec().n_states as u32 {
        let CellState { x, y, heading } = grid.decode(s);
        let t = terrain[y * grid.nx + x] as usize;
        let border = x == 0 || y == 0 || x + 1 == grid.nx || y + 1 == grid.ny;
        for a in 0..na {
            for _ in 0..per_pair {
                let wall = border && rng.random::<f64>() < wall_share;
                let mean = if wall { [0.0; 3] } else { law(t, heading, a) };
                let x = [0.02, 0.01, 0.04].map(|sd| sd * standard_normal(&mut rng));
                out.push(Transition {
                    state: s,
                    action: a as u16,
                    outcome: 13,
                    reward: 0.0,
                    displacement: Some(Displacement {
                        forward_m: (mean[0] + x[0]) as f32,
                        lateral_m: (mean[1] + x[1]) as f32,
                        turn_rad: (mean[2] + x[2]) as f32,
                        wall_contact: wall,
                        off_cell: false,
                    }),
                });
            }
        }
    }
    (out, terrain)
}

/// Feeds the transitions, updates `updates` times, and returns the ARI of the learned cell
/// map (the type of each cell's heading-0 state) against the terrain.
fn learned_ari(
    learner: &mut dyn Learner,
    updates: usize,
    grid: SnakeGrid,
    data: &[Transition],
    terrain: &[u32],
) -> f64 {
    for t in data {
        learner.observe(t, 1.0).unwrap();
    }
    for _ in 0..updates {
        learner.update();
    }
    let types = learner.types();
    // Every heading of a cell has the cell's type.
    for s in 0..types.len() {
        assert_eq!(types[s], types[s - s % 4], "state {s}");
    }
    let cells: Vec<u32> = (0..grid.nx * grid.ny).map(|c| types[4 * c]).collect();
    adjusted_rand_index(&cells, terrain)
}

/// [`learned_ari`] of SC-Rmax told `K`, updated until a restart has run.
fn cell_ari(spec: &EnvSpec, grid: SnakeGrid, data: &[Transition], terrain: &[u32]) -> f64 {
    let cfg = ScRmaxConfig::new(K, 30.0, 5).with_likelihood(OutcomeLikelihood::snake());
    let mut sc = ScRmax::new(spec, cfg).unwrap();
    learned_ari(&mut sc, cfg.restart_every, grid, data, terrain)
}

#[test]
fn one_type_per_cell_recovers_the_terrains_from_relocations() {
    let task = SnakeTaskConfig::default();
    let (spec, grid) = (task.spec(), task.grid);
    assert_eq!(spec.sites.n_sites(), 64);
    assert_eq!(spec.sites.n_frames(), 4);
    // Two samples per (state, action): 72 per cell, half of them at the wall in the 28
    // border cells.
    let (data, terrain) = sample(&spec, grid, 2, 0.5, 1);
    let ari = cell_ari(&spec, grid, &data, &terrain);
    assert!(ari > 0.95, "ARI {ari}");
}

#[test]
fn wall_contacts_would_blur_the_types_if_they_were_in_the_likelihood() {
    // The guarantee above rests on the flag: the same data with the wall flags cleared
    // (so the clamped, motionless relocations count as terrain) scores clearly lower.
    let task = SnakeTaskConfig::default();
    let (spec, grid) = (task.spec(), task.grid);
    let (data, terrain) = sample(&spec, grid, 2, 0.5, 1);
    let flagged = cell_ari(&spec, grid, &data, &terrain);
    let unflagged: Vec<Transition> = data
        .iter()
        .map(|t| {
            let mut t = *t;
            if let Some(d) = &mut t.displacement {
                d.wall_contact = false;
            }
            t
        })
        .collect();
    let blurred = cell_ari(&spec, grid, &unflagged, &terrain);
    assert!(blurred < flagged - 0.1, "{blurred} vs {flagged}");
}

#[test]
fn the_crp_learner_finds_the_number_of_terrains_from_relocations_too() {
    let task = SnakeTaskConfig::default();
    let (spec, grid) = (task.spec(), task.grid);
    let (data, terrain) = sample(&spec, grid, 2, 0.5, 2);
    let base = ScRmaxAutoConfig::new(30.0, 1);
    let cfg = base.with_likelihood(OutcomeLikelihood::snake());
    let mut auto = ScRmaxAuto::new(&spec, cfg).unwrap();
    // A split pass tries each type once, so three splits take three passes and more.
    let ari = learned_ari(&mut auto, 5 * cfg.split_merge_every, grid, &data, &terrain);
    assert_eq!(auto.n_types(), K);
    assert_eq!(auto.clustering().n_types(), K);
    assert!(ari > 0.95, "ARI {ari}");
    // Scored on outcome counts (all the same outcome here) it cannot tell them apart.
    let mut counts_only = ScRmaxAuto::new(&spec, base).unwrap();
    let blind = learned_ari(
        &mut counts_only,
        base.split_merge_every,
        grid,
        &data,
        &terrain,
    );
    assert!(
        blind < 0.1,
        "ARI {blind} from outcome counts that carry no signal"
    );
}
