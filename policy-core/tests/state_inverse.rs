//! `state::scene_of_state`, the inverse of `state::assemble`: the robot and the scene moved to
//! the centres a state carries, with the shapes' sizes of a template scene.

use policy_core::scene::{Obstacle, Point};
use policy_core::shapes::QRect;

#[test]
fn scene_of_state_inverts_assemble_and_keeps_the_shapes_sizes() {
    use policy_core::scene::{Point, Region, Scene};
    use policy_core::state::{assemble, scene_of_state};
    let scene = Scene::<2>::paper_default();
    let robot = Point::new(-8.0, 7.5);
    let s: [f32; 8] = assemble(&robot, &scene);
    let (back, same) = scene_of_state(&s, &scene).unwrap();
    assert_eq!(back, robot);
    assert_eq!(same, scene);
    // Move goal and obstacles: the sizes stay, the centres follow the state.
    let mut moved_state = s;
    moved_state[2..].copy_from_slice(&[1.0, 1.0, -5.0, -5.0, 5.0, -5.0]);
    let (_, moved) = scene_of_state(&moved_state, &scene).unwrap();
    assert_eq!(moved.goal.radius, scene.goal.radius);
    assert_eq!(moved.goal.center, Point::new(1.0, 1.0));
    assert_eq!(moved.obstacles[0].center(), Point::new(-5.0, -5.0));
    assert_eq!(moved.obstacles[1].center(), Point::new(5.0, -5.0));
    assert_eq!(moved.classify(&Point::new(1.0, 1.0)), Region::Goal);
    assert_eq!(moved.classify(&Point::new(-5.0, -5.0)), Region::Collision);
    assert_eq!(moved.classify(&Point::new(-8.0, 7.5)), Region::Free);
    assert!(scene_of_state(&s[..7], &scene).is_none());
}

#[test]
fn a_stitched_obstacle_moves_as_one_piece() {
    let pieces = [
        QRect::new(Point::new(0.0, 0.0), 1.0, 4).unwrap(),
        QRect::new(Point::new(2.0, 0.0), 1.0, 4).unwrap(),
    ];
    let obstacle = Obstacle::Stitched(pieces.iter().cloned().collect());
    assert_eq!(obstacle.center(), Point::new(1.0, 0.0));
    let moved = obstacle.moved_to(Point::new(-3.0, 2.0));
    assert_eq!(moved.center(), Point::new(-3.0, 2.0));
    assert!(moved.contains(&Point::new(-4.0, 2.0)));
    assert!(moved.contains(&Point::new(-2.0, 2.0)));
    assert!(!moved.contains(&Point::new(0.0, 0.0)));
}
