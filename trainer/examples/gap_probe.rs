//! Values along the way through the gap between the two obstacles (docs/LEARNING.md).
//!
//! `cargo run --release -p trainer --example gap_probe -- MODEL.wdrq` prints, on a line
//! through the middle of the 3 m gap of one authors' scene (goal behind the gap), the
//! value-iteration oracle's V and greedy move next to the model's shaped values
//! `max Q - Phi`, its greedy move, and its own one-step model-based target (the backup of
//! the model's values over the oracle's noise samples) so a self-consistent wrong region
//! shows up as a place where the target agrees with the model and both disagree with the
//! oracle.
use policy_core::actions::{action_vector, MOVE_ACTIONS};
use policy_core::reward::{smooth, RewardParams};
use policy_core::scene::{Bounds, Disk, Obstacle, Point, Region, Scene};
use policy_core::state::assemble;
use trainer::fitted::shaping::{ScenePotential, Shaping};
use trainer::model_file::load_network;
use trainer::noise::{NoiseDist, NoiseSource};
use trainer::oracle::{solve::solve, OracleConfig};

fn circle(x: f32, y: f32) -> Obstacle {
    Obstacle::Circle(Disk {
        center: Point::new(x, y),
        radius: 2.0,
    })
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .ok_or("usage: gap_probe MODEL.wdrq")?;
    let bytes = std::fs::read(&path)?;
    let net = load_network(&bytes)?;
    let scene = Scene {
        bounds: Bounds::default(),
        goal: Disk {
            center: Point::new(-1.9, 9.0),
            radius: 2.0,
        },
        obstacles: [circle(-4.2, 4.4), circle(2.8, 4.4)],
    };
    let reward = RewardParams::default();
    let gamma = 0.9;
    let noise = NoiseSource::Dist(NoiseDist::Gaussian { cov: 0.15 });
    let config = OracleConfig {
        grid: 0.1,
        samples: 64,
        ..OracleConfig::default()
    };
    let oracle = solve(&scene, &Default::default(), &reward, &noise, &config)?;
    let phi = ScenePotential::new(Shaping::Straight, None, &scene, reward.r_goal, gamma);
    let samples = oracle.samples().to_vec();
    let shaped = |p: &Point| -> [f32; 9] {
        let s: [f32; 8] = assemble(p, &scene);
        net.q_values(&s)
    };
    let backup = |p: &Point, a: usize| -> f32 {
        let u = action_vector(a).unwrap_or_else(Point::zeros);
        let mut sum = 0.0;
        for w in &samples {
            let z = *p + u + *w;
            let r = smooth(&scene, &reward, &z);
            sum += if scene.classify(&z) == Region::Free {
                let v = shaped(&z)[..MOVE_ACTIONS]
                    .iter()
                    .fold(f32::NEG_INFINITY, |m, &q| m.max(q))
                    .min(0.0);
                r + gamma * (phi.at(&z) + v)
            } else {
                r
            };
        }
        sum / samples.len() as f32 - phi.at(p)
    };
    let x = std::env::args()
        .nth(2)
        .map_or(Ok(-0.7), |v| v.parse::<f32>())?;
    println!("x = {x}: y, oracle V - Phi, oracle move, model max Q_sh, model move, model target max, target move");
    for k in 0..=28 {
        let y = -5.0 + 0.5 * k as f32;
        let p = Point::new(x, y);
        if scene.classify(&p) != Region::Free {
            println!("{y:5.1}  terminal");
            continue;
        }
        let q = shaped(&p);
        let (ma, mq) = best(&q[..MOVE_ACTIONS]);
        let t: Vec<f32> = (0..MOVE_ACTIONS).map(|a| backup(&p, a)).collect();
        let (ta, tq) = best(&t);
        println!(
            "{y:5.1}  oracle {:7.3} a{}   model {mq:7.3} a{ma}   target {tq:7.3} a{ta}",
            oracle.value(&p) - phi.at(&p),
            oracle.action(&p),
        );
    }
    Ok(())
}

fn best(q: &[f32]) -> (usize, f32) {
    q.iter().enumerate().fold(
        (0, f32::NEG_INFINITY),
        |b, (i, &v)| if v > b.1 { (i, v) } else { b },
    )
}
