//! The fast solver against the plain exhaustive recursion, on small random instances.

use chameleon::planner::joint::{Plan, TIE_TOLERANCE};
use chameleon::planner::{
    Camera, CheckBudget, CostKind, NoDeadline, Regions, ScanModel, SearchSettings,
    TransitionMatrix, exhaustive, search,
};
use proptest::prelude::*;

/// A random instance: M regions on a ring, C cameras, horizon N.
#[derive(Debug, Clone)]
struct Instance {
    model: ScanModel,
    belief: Vec<f64>,
    positions: Vec<usize>,
}

fn normalise(v: &mut [f64]) {
    let s: f64 = v.iter().sum();
    v.iter_mut().for_each(|x| *x /= s);
}

prop_compose! {
    fn instance()(m in 2usize..=5, c in 1usize..=3, n in 1usize..=3)
        (raw_a in prop::collection::vec(prop::collection::vec(0.0f64..1.0, m + 1), m + 1),
         zeros in prop::collection::vec(prop::bool::weighted(0.3), (m + 1) * (m + 1)),
         d in prop::collection::vec(prop_oneof![Just(1.0), Just(0.0), 0.0f64..1.0], m),
         reach in prop::collection::vec(prop::collection::vec(prop::bool::ANY, m), c),
         starts in prop::collection::vec(0usize..100, c),
         kinds in prop::collection::vec(0usize..3, c),
         costs in prop::collection::vec(prop::collection::vec(prop_oneof![0.0f64..10.0, Just(f64::INFINITY)], m + 1), (m + 1) * c),
         reward in prop_oneof![0.0f64..60.0, Just(30.0)],
         mut belief in prop::collection::vec(prop_oneof![Just(0.0), 0.0f64..1.0], m + 1),
         m in Just(m), c in Just(c), n in Just(n))
        -> Instance
    {
        // A: random columns with some zeros, each normalised; a zero column gets its diagonal.
        let mut rows = vec![vec![0.0; m + 1]; m + 1];
        for j in 0..=m {
            let mut col: Vec<f64> = (0..=m)
                .map(|i| if zeros[i * (m + 1) + j] { 0.0 } else { raw_a[i][j] })
                .collect();
            if col.iter().sum::<f64>() <= 1e-9 {
                col[j] = 1.0;
            }
            normalise(&mut col);
            for i in 0..=m {
                rows[i][j] = col[i];
            }
        }
        let regions = Regions::ring(m).unwrap();
        let a = TransitionMatrix::try_new(m, rows).unwrap();
        let mut cameras = Vec::new();
        let mut positions = Vec::new();
        for l in 0..c {
            let mut r: Vec<usize> = (1..=m).filter(|&i| reach[l][i - 1]).collect();
            if r.is_empty() {
                r.push(1 + l % m);
            }
            let start = r[starts[l] % r.len()];
            let kind = match kinds[l] {
                0 => CostKind::QuadraticSteps,
                1 => CostKind::Angular { scan: 1.0, per_degree: 0.05 },
                // A random matrix whose diagonal is finite, so nobody is stuck.
                _ => CostKind::Matrix((0..=m).map(|i| {
                    (0..=m).map(|j| if i == j { costs[l * (m + 1) + i][j].min(5.0) } else { costs[l * (m + 1) + i][j] }).collect()
                }).collect()),
            };
            cameras.push(Camera::try_new(&format!("c{l}"), &regions, &r, start, &kind).unwrap());
            positions.push(start);
        }
        if belief.iter().sum::<f64>() <= 1e-9 {
            belief[0] = 1.0;
        }
        normalise(&mut belief);
        let model = ScanModel::try_new(regions, a, &d, cameras, reward, n).unwrap();
        Instance { model, belief, positions }
    }
}

/// True when some first action's value sits so close to the tie threshold that rounding could
/// put it on either side: then the tie rule itself is ill-conditioned and only values compare.
fn tie_threshold_is_ambiguous(values: &[f64]) -> bool {
    let best = values.iter().copied().fold(f64::INFINITY, f64::min);
    values
        .iter()
        .any(|&v| ((v - best) - TIE_TOLERANCE).abs() < 1e-9 * (1.0 + best.abs()))
}

/// The exhaustive recursion's value of every first joint action.
fn first_action_values(model: &ScanModel, belief: &[f64], positions: &[usize]) -> Vec<f64> {
    exhaustive::first_action_values(model, belief, positions)
        .unwrap()
        .into_iter()
        .map(|(_, v)| v)
        .collect()
}

/// `got` is `reference`'s plan: the same value to 1e-9 (relative) and, unless
/// the tie rule is ambiguous on the first actions' `values`, the same action.
fn same_plan(got: &Plan, reference: &Plan, values: &[f64]) -> Result<(), TestCaseError> {
    prop_assert!(
        (got.value - reference.value).abs() <= 1e-9 * (1.0 + reference.value.abs()),
        "value {} vs reference {}",
        got.value,
        reference.value
    );
    if !tie_threshold_is_ambiguous(values) {
        prop_assert_eq!(&got.action, &reference.action);
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, failure_persistence: None, .. ProptestConfig::default() })]

    #[test]
    fn fast_solver_equals_exhaustive_recursion(inst in instance()) {
        let oracle = exhaustive::plan(&inst.model, &inst.belief, &inst.positions).unwrap();
        let values = first_action_values(&inst.model, &inst.belief, &inst.positions);
        for settings in [
            SearchSettings { memoise: false, ..SearchSettings::serial() },
            // Threads forced on, whatever the size of the root.
            SearchSettings { threads: 2, parallel_min_actions: 0, parallel_min_open: 0, ..SearchSettings::default() },
        ] {
            let fast = search::plan(&inst.model, &inst.belief, &inst.positions, &settings).unwrap();
            same_plan(&fast, &oracle, &values)?;
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, failure_persistence: None, .. ProptestConfig::default() })]

    /// The anytime search: with time to spare it is the exact answer of the full horizon; cut
    /// short by a budget of `checks` deadline checks, it is the exact answer of the horizon it
    /// reports (the oracle's over that horizon), never less than 1, and a larger budget never
    /// reaches a shorter horizon.
    #[test]
    fn the_anytime_search_is_exact_for_the_horizon_it_reached(inst in instance(), checks in 0u64..40) {
        let settings = SearchSettings::serial();
        let full = search::plan_anytime(&inst.model, &inst.belief, &inst.positions, &settings, &NoDeadline).unwrap();
        let exact = search::plan(&inst.model, &inst.belief, &inst.positions, &settings).unwrap();
        prop_assert_eq!(full.horizon, inst.model.horizon);
        prop_assert!(full.complete);
        prop_assert_eq!(&full.plan, &exact);
        let mut reached = 0;
        for budget in [checks, checks + 20, checks * 4 + 50] {
            let cut = search::plan_anytime(&inst.model, &inst.belief, &inst.positions, &settings, &CheckBudget::new(budget)).unwrap();
            prop_assert!(cut.horizon >= 1 && cut.horizon <= inst.model.horizon);
            prop_assert!(cut.horizon >= reached, "budget {budget}: horizon {} after {reached}", cut.horizon);
            reached = cut.horizon;
            prop_assert_eq!(cut.complete, cut.horizon == inst.model.horizon);
            let shorter = inst.model.with_horizon(cut.horizon).unwrap();
            let oracle = exhaustive::plan(&shorter, &inst.belief, &inst.positions).unwrap();
            let values = first_action_values(&shorter, &inst.belief, &inst.positions);
            same_plan(&cut.plan, &oracle, &values)?;
        }
    }
}

/// On the four-camera seed case at N = 4 a budget of deadline checks stops the deepening at a
/// shorter horizon, and the search still answers with that horizon's exact plan; an expired
/// deadline leaves N = 1, which always finishes.
#[test]
fn a_deadline_on_a_big_case_returns_the_deepest_finished_horizon() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/scan_1d_four_cameras.toml");
    let scenario = chameleon::planner::Scenario::from_file(&path).unwrap();
    let model = scenario.model.with_horizon(4).unwrap();
    let belief = scenario.initial_belief.belief(&model).unwrap();
    let positions = model.start_positions();
    let settings = SearchSettings::serial();
    let expired = || true;
    let one =
        search::plan_anytime(&model, belief.as_slice(), &positions, &settings, &expired).unwrap();
    assert_eq!((one.horizon, one.complete), (1, false));
    let n1 = search::plan(
        &model.with_horizon(1).unwrap(),
        belief.as_slice(),
        &positions,
        &settings,
    )
    .unwrap();
    assert_eq!(one.plan, n1);
    let some = search::plan_anytime(
        &model,
        belief.as_slice(),
        &positions,
        &settings,
        &CheckBudget::new(50),
    )
    .unwrap();
    assert!(
        some.horizon >= 2 && some.horizon < 4,
        "horizon {}",
        some.horizon
    );
    let exact = search::plan(
        &model.with_horizon(some.horizon).unwrap(),
        belief.as_slice(),
        &positions,
        &settings,
    )
    .unwrap();
    assert_eq!(some.plan, exact);
}

#[test]
fn ties_go_to_the_lexicographically_smallest_joint_action() {
    // Two symmetric regions, one camera that reaches both from region 1 at equal cost: the
    // values are equal and the answer must be region 1 (smallest), by both solvers.
    let regions = Regions::ring(2).unwrap();
    let a = TransitionMatrix::try_new(
        2,
        vec![
            vec![1.0, 0.0, 0.0],
            vec![0.0, 1.0, 0.0],
            vec![0.0, 0.0, 1.0],
        ],
    )
    .unwrap();
    let cost = CostKind::Matrix(vec![
        vec![f64::INFINITY; 3],
        vec![f64::INFINITY, 1.0, 1.0],
        vec![f64::INFINITY, 1.0, 1.0],
    ]);
    let cam = Camera::try_new("only", &regions, &[1, 2], 2, &cost).unwrap();
    let model = ScanModel::try_new(regions, a, &[1.0], vec![cam], 10.0, 2).unwrap();
    let belief = [0.0, 0.5, 0.5];
    let oracle = exhaustive::plan(&model, &belief, &[2]).unwrap();
    let fast = search::plan(&model, &belief, &[2], &SearchSettings::default()).unwrap();
    assert_eq!(oracle.action.0, vec![1]);
    assert_eq!(fast.action.0, vec![1]);
    // Value: 1 + 0.5 * 10 + 0.5 * (1 + 0 * 10) = 6.5 (look at 1, then at 2 for sure).
    assert!((oracle.value - 6.5).abs() < 1e-12);
    assert!((fast.value - 6.5).abs() < 1e-12);
}

prop_compose! {
    /// Seed-like instances: a ring with the parametric A, arcs of reach, the seed's cost. Their
    /// symmetry makes many exact ties, which both solvers must break the same way.
    fn seed_like()(m in 6usize..=8, appearance in 0.05f64..0.5, staying in 0.2f64..0.7,
                   exit in 0.0f64..0.3, reward in 5.0f64..300.0, c in 1usize..=3,
                   arcs in prop::collection::vec((0usize..8, 2usize..=4), 3),
                   steps_before in 0usize..4)
        -> (Instance, usize)
    {
        let regions = Regions::ring(m).unwrap();
        let a = chameleon::planner::TransitionParams {
            appearance, appearance_weights: None, staying, exit: exit.min(1.0 - staying), paths: vec![],
        }.build(&regions).unwrap();
        let mut cameras = Vec::new();
        let mut positions = Vec::new();
        for (l, &(from, len)) in arcs.iter().take(c).enumerate() {
            let reach: Vec<usize> = (0..len).map(|k| (from + k) % m + 1).collect();
            let start = reach[0];
            cameras.push(Camera::try_new(&format!("c{l}"), &regions, &reach, start, &CostKind::QuadraticSteps).unwrap());
            positions.push(start);
        }
        let belief = a.stationary();
        let model = ScanModel::try_new(regions, a, &[1.0], cameras, reward, 3).unwrap();
        (Instance { model, belief, positions }, steps_before)
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 60, failure_persistence: None, .. ProptestConfig::default() })]

    #[test]
    fn fast_solver_equals_exhaustive_on_seed_like_runs((inst, steps_before) in seed_like()) {
        // Walk a few receding-horizon steps with the oracle, comparing at every step.
        let mut belief = chameleon::planner::Belief::try_new(inst.belief.clone(), inst.model.size()).unwrap();
        let mut positions = inst.positions.clone();
        let planner = chameleon::planner::Planner::new(inst.model.clone());
        let threaded = chameleon::planner::Planner::with_settings(inst.model.clone(), SearchSettings {
            threads: 2, parallel_min_actions: 0, parallel_min_open: 0, ..SearchSettings::default()
        });
        for _ in 0..=steps_before {
            let oracle = planner.plan_exhaustive(&belief, &positions).unwrap();
            let fast = planner.plan(&belief, &positions).unwrap();
            let fast_threaded = threaded.plan(&belief, &positions).unwrap();
            prop_assert_eq!(&fast_threaded, &fast);
            let values = first_action_values(&inst.model, belief.as_slice(), &positions);
            same_plan(&fast, &oracle, &values)?;
            planner.advance_without_detection(&mut belief, &oracle.action).unwrap();
            positions = oracle.action.0.clone();
        }
    }
}

#[test]
fn near_certain_capture_matches_the_oracle() {
    // P_1 = 1 - 1e-15 and d = 1: P_f is rounding noise; the fast solver must not divide by it.
    let regions = Regions::ring(3).unwrap();
    let a = chameleon::planner::TransitionParams {
        appearance: 0.3,
        appearance_weights: None,
        staying: 0.6,
        exit: 0.2,
        paths: vec![],
    }
    .build(&regions)
    .unwrap();
    let cams = vec![
        Camera::try_new("a", &regions, &[1, 2], 1, &CostKind::QuadraticSteps).unwrap(),
        Camera::try_new("b", &regions, &[2, 3], 3, &CostKind::QuadraticSteps).unwrap(),
    ];
    let model = ScanModel::try_new(regions, a, &[1.0], cams, 50.0, 3).unwrap();
    let belief = [0.5e-15, 1.0 - 1e-15, 0.25e-15, 0.25e-15];
    let oracle = exhaustive::plan(&model, &belief, &[1, 3]).unwrap();
    let fast = search::plan(&model, &belief, &[1, 3], &SearchSettings::default()).unwrap();
    assert_eq!(fast.action, oracle.action);
    assert!(
        (fast.value - oracle.value).abs() < 1e-9,
        "{} vs {}",
        fast.value,
        oracle.value
    );
}

#[test]
fn branch_and_bound_searches_a_small_part_of_the_tree() {
    // The four-camera case from its start: 256 joint actions per level, horizon 3, so the
    // exhaustive recursion evaluates 256 + 256^2 + 256^3 = 16.8 million joint actions.
    let path = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("config/scan_1d_four_cameras.toml");
    let scenario = chameleon::planner::Scenario::from_file(&path).unwrap();
    let model = &scenario.model;
    let belief = scenario.initial_belief.belief(model).unwrap();
    let positions = model.start_positions();
    let (plan, stats) = search::plan_with_stats(
        model,
        belief.as_slice(),
        &positions,
        &SearchSettings::serial(),
    )
    .unwrap();
    eprintln!("{stats:?}");
    let exhaustive_nodes = 256u64 + 256 * 256 + 256 * 256 * 256;
    let searched = stats.bounds + stats.last_steps;
    assert!(searched * 100 < exhaustive_nodes, "{stats:?}");
    assert_eq!(
        plan,
        search::plan(
            model,
            belief.as_slice(),
            &positions,
            &SearchSettings::serial()
        )
        .unwrap()
    );
}

prop_compose! {
    /// Cameras of one kind: the same reach and the same costs, so interchangeable, on one region
    /// or on their own; with `kinds_differ` the last camera pays another cost for the same
    /// moves, so it is no one's twin (its swapped actions have other values).
    fn twins()(m in 3usize..=5, c in 2usize..=3, n in 1usize..=3)
        (raw_a in prop::collection::vec(prop::collection::vec(0.0f64..1.0, m + 1), m + 1),
         d in prop::collection::vec(prop_oneof![Just(1.0), 0.0f64..1.0], m),
         reach in prop::collection::vec(prop::bool::ANY, m),
         starts in prop::collection::vec(0usize..100, c),
         same_start in prop::bool::ANY,
         kinds_differ in prop::bool::ANY,
         costs in prop::collection::vec(prop::collection::vec(prop_oneof![0.0f64..10.0, Just(f64::INFINITY)], m + 1), m + 1),
         reward in prop_oneof![0.0f64..60.0, Just(30.0)],
         mut belief in prop::collection::vec(prop_oneof![Just(0.0), 0.0f64..1.0], m + 1),
         m in Just(m), c in Just(c), n in Just(n))
        -> (Instance, bool)
    {
        let mut rows = vec![vec![0.0; m + 1]; m + 1];
        for j in 0..=m {
            let mut col: Vec<f64> = (0..=m).map(|i| raw_a[i][j]).collect();
            if col.iter().sum::<f64>() <= 1e-9 {
                col[j] = 1.0;
            }
            normalise(&mut col);
            for i in 0..=m {
                rows[i][j] = col[i];
            }
        }
        let regions = Regions::ring(m).unwrap();
        let a = TransitionMatrix::try_new(m, rows).unwrap();
        let mut r: Vec<usize> = (1..=m).filter(|&i| reach[i - 1]).collect();
        if r.len() < 2 {
            r = vec![1, 2];
        }
        let matrix: Vec<Vec<f64>> = (0..=m)
            .map(|i| (0..=m).map(|j| if i == j { costs[i][j].min(5.0) } else { costs[i][j] }).collect())
            .collect();
        let doubled: Vec<Vec<f64>> = matrix.iter().map(|row| row.iter().map(|x| 2.0 * x + 0.5).collect()).collect();
        let mut cameras = Vec::new();
        let mut positions = Vec::new();
        for l in 0..c {
            let start = r[if same_start { starts[0] } else { starts[l] } % r.len()];
            let kind = if kinds_differ && l == c - 1 { &doubled } else { &matrix };
            cameras.push(Camera::try_new(&format!("c{l}"), &regions, &r, start, &CostKind::Matrix(kind.clone())).unwrap());
            positions.push(start);
        }
        if belief.iter().sum::<f64>() <= 1e-9 {
            belief[0] = 1.0;
        }
        normalise(&mut belief);
        let model = ScanModel::try_new(regions, a, &d, cameras, reward, n).unwrap();
        (Instance { model, belief, positions }, kinds_differ)
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, failure_persistence: None, .. ProptestConfig::default() })]

    /// The reduction to ordered joint actions for interchangeable cameras (and its absence for
    /// cameras that only look alike) keeps the exhaustive oracle's answer, and after a few
    /// receding-horizon steps too (the cameras part and meet again).
    #[test]
    fn interchangeable_cameras_plan_as_the_oracle((inst, _kinds_differ) in twins(), steps in 0usize..3) {
        let mut belief = chameleon::planner::Belief::try_new(inst.belief.clone(), inst.model.size()).unwrap();
        let mut positions = inst.positions.clone();
        let planner = chameleon::planner::Planner::new(inst.model.clone());
        for _ in 0..=steps {
            let oracle = exhaustive::plan(&inst.model, belief.as_slice(), &positions).unwrap();
            let values = first_action_values(&inst.model, belief.as_slice(), &positions);
            for settings in [
                SearchSettings::serial(),
                SearchSettings { memoise: false, ..SearchSettings::serial() },
                SearchSettings { threads: 2, parallel_min_actions: 0, parallel_min_open: 0, ..SearchSettings::default() },
            ] {
                let fast = search::plan(&inst.model, belief.as_slice(), &positions, &settings).unwrap();
                let deepened = search::plan_anytime(&inst.model, belief.as_slice(), &positions, &settings, &NoDeadline).unwrap();
                for got in [&fast, &deepened.plan] {
                    same_plan(got, &oracle, &values)?;
                }
            }
            // A certain capture leaves no belief to go on with.
            if planner.advance_without_detection(&mut belief, &oracle.action).is_err() {
                break;
            }
            positions = oracle.action.0.clone();
        }
    }

    /// The symmetric search against the full one (every joint action searched, `symmetry:
    /// false`): the same action, tie rule included, and the same value, step after step.
    #[test]
    fn the_symmetric_search_returns_the_full_search_action((inst, _kinds_differ) in twins(), steps in 0usize..4) {
        let mut belief = chameleon::planner::Belief::try_new(inst.belief.clone(), inst.model.size()).unwrap();
        let mut positions = inst.positions.clone();
        let planner = chameleon::planner::Planner::new(inst.model.clone());
        for _ in 0..=steps {
            let full_settings = SearchSettings { symmetry: false, ..SearchSettings::serial() };
            let full = search::plan(&inst.model, belief.as_slice(), &positions, &full_settings).unwrap();
            let values = first_action_values(&inst.model, belief.as_slice(), &positions);
            for settings in [
                SearchSettings::serial(),
                SearchSettings { memoise: false, ..SearchSettings::serial() },
            ] {
                let sym = search::plan(&inst.model, belief.as_slice(), &positions, &settings).unwrap();
                let deepened = search::plan_anytime(&inst.model, belief.as_slice(), &positions, &settings, &NoDeadline).unwrap();
                for got in [&sym, &deepened.plan] {
                    same_plan(got, &full, &values)?;
                }
            }
            if planner.advance_without_detection(&mut belief, &full.action).is_err() {
                break;
            }
            positions = full.action.0.clone();
        }
    }
}

/// Three cameras of one kind over one ring, all starting on region 1, for 30 receding-horizon
/// steps at N = 3: at every step the symmetric search sends the full search's joint action
/// (values equal to 1e-9) and bounds fewer joint actions whenever two cameras share a region.
#[test]
fn three_interchangeable_cameras_plan_as_the_full_search_for_30_steps() {
    let regions = Regions::ring(8).unwrap();
    let a = chameleon::planner::TransitionParams {
        appearance: 0.2,
        appearance_weights: None,
        staying: 0.6,
        exit: 0.1,
        paths: vec![],
    }
    .build(&regions)
    .unwrap();
    let reach: Vec<usize> = (1..=8).collect();
    let cameras: Vec<Camera> = (0..3)
        .map(|l| {
            Camera::try_new(
                &format!("c{l}"),
                &regions,
                &reach,
                1,
                &CostKind::QuadraticSteps,
            )
            .unwrap()
        })
        .collect();
    let model = ScanModel::try_new(regions, a.clone(), &[0.8], cameras, 60.0, 3).unwrap();
    let planner = chameleon::planner::Planner::new(model.clone());
    let mut belief = chameleon::planner::Belief::try_new(a.stationary(), model.size()).unwrap();
    let mut positions = vec![1, 1, 1];
    let full_settings = SearchSettings {
        symmetry: false,
        ..SearchSettings::serial()
    };
    let mut shared_steps = 0;
    for step in 0..30 {
        let (full, full_stats) =
            search::plan_with_stats(&model, belief.as_slice(), &positions, &full_settings).unwrap();
        let (sym, sym_stats) = search::plan_with_stats(
            &model,
            belief.as_slice(),
            &positions,
            &SearchSettings::serial(),
        )
        .unwrap();
        let deepened = search::plan_anytime(
            &model,
            belief.as_slice(),
            &positions,
            &SearchSettings::serial(),
            &NoDeadline,
        )
        .unwrap();
        assert_eq!(sym.action, full.action, "step {step} from {positions:?}");
        assert_eq!(
            deepened.plan.action, full.action,
            "step {step} from {positions:?}"
        );
        assert!(
            (sym.value - full.value).abs() <= 1e-9 * (1.0 + full.value),
            "step {step}"
        );
        let shared = (0..3).any(|k| (0..k).any(|l| positions[k] == positions[l]));
        if shared {
            shared_steps += 1;
            assert!(
                sym_stats.bounds < full_stats.bounds,
                "step {step}: {sym_stats:?} against {full_stats:?}"
            );
        }
        planner
            .advance_without_detection(&mut belief, &full.action)
            .unwrap();
        positions = full.action.0.clone();
    }
    // The start has all three on region 1.
    assert!(shared_steps >= 1);
}

/// Two cameras of one kind on one region search only the ordered joint actions (j_1 <= j_2);
/// a camera that reaches the same regions at other costs is searched in full.
#[test]
fn interchangeable_cameras_on_one_region_search_ordered_actions_only() {
    let regions = Regions::ring(5).unwrap();
    let a = chameleon::planner::TransitionParams {
        appearance: 0.3,
        appearance_weights: None,
        staying: 0.6,
        exit: 0.1,
        paths: vec![],
    }
    .build(&regions)
    .unwrap();
    let reach = [1, 2, 3, 4];
    let twin =
        |name: &str, kind: CostKind| Camera::try_new(name, &regions, &reach, 2, &kind).unwrap();
    let angular = CostKind::Angular {
        scan: 1.0,
        per_degree: 0.05,
    };
    let alike = vec![
        twin("a", CostKind::QuadraticSteps),
        twin("b", CostKind::QuadraticSteps),
    ];
    let unlike = vec![twin("a", CostKind::QuadraticSteps), twin("b", angular)];
    let belief = a.stationary();
    let bounds = |cameras: Vec<Camera>| {
        let model =
            ScanModel::try_new(regions.clone(), a.clone(), &[0.9], cameras, 40.0, 1).unwrap();
        let (plan, stats) =
            search::plan_with_stats(&model, &belief, &[2, 2], &SearchSettings::serial()).unwrap();
        let oracle = exhaustive::plan(&model, &belief, &[2, 2]).unwrap();
        assert_eq!(plan.action, oracle.action);
        assert!((plan.value - oracle.value).abs() < 1e-12);
        stats.bounds
    };
    // Four moves each: 4 * 5 / 2 = 10 ordered actions against 16.
    assert_eq!(bounds(alike), 10);
    assert_eq!(bounds(unlike), 16);
}

/// Joint actions searched by the exhaustive recursion over `horizon` steps (its leaves).
fn leaves(inst: &Instance, horizon: usize) -> f64 {
    let per_step: f64 = inst
        .model
        .cameras
        .iter()
        .map(|c| c.reachable.len() as f64)
        .product();
    per_step.powi(horizon as i32)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 120, failure_persistence: None, max_global_rejects: 100_000, .. ProptestConfig::default() })]

    /// N = 4 and 5, where nodes three or more steps from the end are searched below the root
    /// (their cheap bounds from `A P`, their cutoffs and the deepening floors all in play),
    /// against the exhaustive recursion on instances small enough for it.
    #[test]
    fn fast_solver_equals_exhaustive_recursion_at_n_4_and_5(inst in instance(), horizon in 4usize..=5) {
        prop_assume!(leaves(&inst, horizon) <= 400_000.0);
        let inst = Instance { model: inst.model.with_horizon(horizon).unwrap(), ..inst };
        let oracle = exhaustive::plan(&inst.model, &inst.belief, &inst.positions).unwrap();
        let values = first_action_values(&inst.model, &inst.belief, &inst.positions);
        for settings in [
            SearchSettings::serial(),
            SearchSettings { memoise: false, ..SearchSettings::serial() },
            SearchSettings { threads: 2, parallel_min_actions: 0, parallel_min_open: 0, ..SearchSettings::default() },
        ] {
            let fast = search::plan(&inst.model, &inst.belief, &inst.positions, &settings).unwrap();
            let deepened = search::plan_anytime(&inst.model, &inst.belief, &inst.positions, &settings, &NoDeadline).unwrap();
            for got in [&fast, &deepened.plan] {
                same_plan(got, &oracle, &values)?;
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 40, failure_persistence: None, max_global_rejects: 100_000, .. ProptestConfig::default() })]

    /// Seed-like runs at N = 4 (one or two cameras), a few receding-horizon steps each.
    #[test]
    fn fast_solver_equals_exhaustive_on_seed_like_runs_at_n_4((inst, steps_before) in seed_like()) {
        prop_assume!(leaves(&inst, 4) <= 400_000.0);
        let model = inst.model.with_horizon(4).unwrap();
        let mut belief = chameleon::planner::Belief::try_new(inst.belief.clone(), model.size()).unwrap();
        let mut positions = inst.positions.clone();
        let planner = chameleon::planner::Planner::new(model.clone());
        for _ in 0..=steps_before.min(2) {
            let oracle = planner.plan_exhaustive(&belief, &positions).unwrap();
            let fast = planner.plan(&belief, &positions).unwrap();
            let values = first_action_values(&model, belief.as_slice(), &positions);
            same_plan(&fast, &oracle, &values)?;
            planner.advance_without_detection(&mut belief, &oracle.action).unwrap();
            positions = oracle.action.0.clone();
        }
    }
}
