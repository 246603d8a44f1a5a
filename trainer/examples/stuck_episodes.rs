//! Where do a model's wandering episodes end? (docs/LEARNING.md, "What fails")
//!
//! `cargo run --release -p trainer --example stuck_episodes -- MODEL.wdrq` plays 3000
//! episodes of the authors' scenes at Sigma 0.15 (seed 99) and counts the episodes that
//! neither reached the goal nor collided: how many ended within 1.5 m of an obstacle or the
//! border, how many moved less than 4 m in their last 20 steps (stuck), how many started more
//! than 15 m from the goal; the first 12 are printed.
use policy_core::scene::{Point, Region};
use trainer::env::{episode_rng, Env, Mode, SceneGenerator};
use trainer::model_file::with_policy;
use trainer::noise::{NoiseDist, NoiseSource};

fn main() {
    let path = std::env::args().nth(1).unwrap();
    let bytes = std::fs::read(path).unwrap();
    let noise = NoiseSource::Dist(NoiseDist::Gaussian { cov: 0.15 });
    let gen = SceneGenerator::Authors;
    with_policy(&bytes, |policy| {
        let (mut wander, mut n) = (0, 0);
        let mut near_obs = 0; let mut near_border = 0; let mut far = 0; let mut osc = 0;
        for k in 0..3000u64 {
            let mut rng = episode_rng(99, k);
            let (scene, start) = gen.sample(&mut rng, 20.0).unwrap();
            let mut env = Env::new(scene.clone(), start, Default::default(), Default::default(), Mode::Eval).unwrap();
            let mut traj = vec![start];
            while !env.is_done() {
                let a = if env.in_terminal() { 8 } else { policy(&env.state()) };
                let w = noise.sample(&mut rng);
                env.step(a, w).unwrap();
                traj.push(env.position());
            }
            n += 1;
            if env.region() == Region::Free {
                wander += 1;
                let p = env.position();
                let dg = (p - scene.goal.center).norm();
                let dobs = scene.obstacles.iter().map(|o| -o.signed_distance(&p)).fold(f32::INFINITY, f32::min);
                let db = (10.0 - p.x.abs()).min(10.0 - p.y.abs());
                // displacement over the last 20 steps
                let disp = (traj[traj.len()-1] - traj[traj.len()-21]).norm();
                if dobs < 1.5 { near_obs += 1; }
                if db < 1.5 { near_border += 1; }
                if disp < 4.0 { osc += 1; }
                if (start - scene.goal.center).norm() > 15.0 { far += 1; }
                let c0 = match &scene.obstacles[0] { policy_core::scene::Obstacle::Circle(d) => d.center, _ => Point::new(0.0, 0.0) };
                if wander <= 12 {
                    println!("start ({:.1},{:.1}) goal ({:.1},{:.1}) obs ({:.1},{:.1}) end ({:.1},{:.1}) dgoal {dg:.1} dobs {dobs:.1} dborder {db:.1} disp20 {disp:.1}",
                        start.x, start.y, scene.goal.center.x, scene.goal.center.y,
                        c0.x, c0.y, p.x, p.y);
                }
            }
        }
        println!("{wander}/{n} wander; near obstacle {near_obs}, near border {near_border}, oscillating {osc}, far start {far}");
    }).unwrap();
}
