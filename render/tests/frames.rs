//! Frames drawn with no display: MuJoCo's renderer in Mesa's offscreen context, and the
//! classic-control drawings. Each must show something, change as the state does, and be the
//! same for the same state.

use pofd_core::Env;
use pofd_render::{Camera, ClipOptions, Error, Frame, Renderer};

/// The pixels not of the frame's most common colour (its background), and how many colours
/// it has.
fn colour_spread(frame: &Frame) -> (usize, usize) {
    let mut counts = std::collections::HashMap::new();
    for px in frame.rgb.chunks_exact(3) {
        *counts.entry([px[0], px[1], px[2]]).or_insert(0usize) += 1;
    }
    let most = counts.values().copied().max().unwrap_or(0);
    ((frame.width * frame.height) as usize - most, counts.len())
}

fn differing_share(a: &Frame, b: &Frame) -> f64 {
    let differing = a
        .rgb
        .chunks_exact(3)
        .zip(b.rgb.chunks_exact(3))
        .filter(|(x, y)| x != y)
        .count();
    differing as f64 / (a.width * a.height) as f64
}

/// Frames of the state after reset and after `steps` steps of `action`, and the first
/// state's frame again.
fn frames(env: &str, width: u32, height: u32, action: &[f64], steps: usize) -> [Frame; 3] {
    let mut renderer = Renderer::new(env, width, height, &Camera::Default).unwrap();
    let mut sim = pofd_actor::envs::make(env).unwrap();
    let mut obs = vec![0.0; sim.spec().obs_dim];
    sim.reset(Some(3), &mut obs).unwrap();
    let start = sim.state();
    let first = renderer.frame(&start).unwrap();
    for _ in 0..steps {
        sim.step(action, &mut obs).unwrap();
    }
    let later = renderer.frame(&sim.state()).unwrap();
    let again = renderer.frame(&start).unwrap();
    [first, later, again]
}

/// `first` shows at least `min_drawn` pixels off its background in `min_colours` colours or
/// more, `later` differs from it, `again` equals it.
fn check(env: &str, [first, later, again]: [Frame; 3], min_drawn: usize, min_colours: usize) {
    let (w, h) = (first.width, first.height);
    assert_eq!(first.rgb.len(), (w * h * 3) as usize);
    let (drawn, colours) = colour_spread(&first);
    assert!(
        drawn >= min_drawn && colours >= min_colours,
        "{env}: frame looks blank ({drawn} pixels off the background, {colours} colours)"
    );
    let moved = differing_share(&first, &later);
    assert!(
        moved > 0.0005,
        "{env}: frame did not change as the state did ({moved})"
    );
    assert_eq!(first, again, "{env}: the same state drew two frames");
}

#[test]
fn hopper_is_drawn_offscreen_by_mujocos_renderer() {
    let drawn = frames("Hopper-v4", 160, 120, &[1.0, -1.0, 0.5], 25);
    // The floor, sky and body: most of the frame is drawn, in many shades.
    check("Hopper-v4", drawn, 160 * 120 / 4, 50);
}

#[test]
fn humanoid_and_reacher_are_drawn_from_their_own_cameras() {
    check(
        "Humanoid-v4",
        frames("Humanoid-v4", 96, 96, &[0.4; 17], 20),
        96 * 96 / 4,
        50,
    );
    check(
        "Reacher-v4",
        frames("Reacher-v4", 96, 96, &[1.0, 1.0], 20),
        96 * 96 / 4,
        20,
    );
}

#[test]
fn cartpole_and_mountaincar_are_drawn_as_gymnasium_draws_them() {
    let [first, later, again] = frames("CartPole-v1", 600, 400, &[1.0], 12);
    // The cart (black) sits on the track at gymnasium's y = 100 (300 from the top).
    let at = |f: &Frame, x: u32, y: u32| {
        let i = ((y * f.width + x) * 3) as usize;
        [f.rgb[i], f.rgb[i + 1], f.rgb[i + 2]]
    };
    assert_eq!(at(&first, 300, 305), [0, 0, 0], "the cart is at the centre");
    assert_eq!(
        at(&first, 5, 100),
        [255, 255, 255],
        "the background is white"
    );
    // White but for the cart (50 x 30), the pole (10 x 125), the axle and the track.
    check("CartPole-v1", [first, later, again], 2500, 4);
    // The hill's line, the car (20 x 10 at half size), its wheels and the flag.
    check(
        "MountainCar-v0",
        frames("MountainCar-v0", 300, 200, &[2.0], 30),
        300,
        4,
    );
}

#[test]
fn a_demonstration_is_replayed_frame_by_frame() {
    // Embedded: a path baked in at compile time names the clone that built this binary (CI
    // reuses one target directory across clones).
    let bytes = include_bytes!("../../demos/hopper-v4.npz");
    let spec = pofd_core::env::spec("Hopper-v4").unwrap();
    let (demo, _) = pofd_demo_store::npz::import(bytes, spec, "hopper-v4.npz").unwrap();
    let options = ClipOptions {
        episodes: 1,
        width: 64,
        height: 64,
        camera: Camera::Default,
        seed: 0,
        max_fps: 50.0,
    };
    let clip = pofd_render::demo_clip(&demo, "Hopper-v4", &options).unwrap();
    // 125 steps a second drawn every third step, and the last state.
    let length = demo.episode_lengths[0];
    assert_eq!(clip.lengths, vec![length]);
    assert_eq!(
        clip.frames.len(),
        length.div_ceil(3) + usize::from((length - 1) % 3 != 0)
    );
    assert!((clip.fps - 125.0 / 3.0).abs() < 1e-9);
    assert_ne!(clip.frames[0], clip.frames[clip.frames.len() / 2]);
    let wrong = pofd_render::demo_clip(&demo, "Walker2d-v4", &options).unwrap_err();
    assert!(wrong.to_string().contains("another env"), "{wrong}");
}

#[test]
fn bad_cameras_and_sizes_are_refused_by_name() {
    let Err(e) = Renderer::new("Hopper-v4", 64, 64, &Camera::Named("side".into())) else {
        panic!("an unknown camera was accepted");
    };
    assert!(matches!(e, Error::UnknownCamera { .. }), "{e}");
    assert!(
        e.to_string().contains("track"),
        "the valid cameras are named: {e}"
    );
    let Err(e) = Renderer::new("CartPole-v1", 8, 8, &Camera::Default) else {
        panic!("an 8x8 frame was accepted");
    };
    assert!(e.to_string().contains("16 to 4096"), "{e}");
}
