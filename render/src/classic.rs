//! CartPole and MountainCar drawn as gymnasium's `rgb_array` mode draws them (its pygame code,
//! coordinates and colours, on its 600 x 400 screen scaled to the frame's size).

use pofd_core::SimState;

use crate::Frame;
use crate::error::Result;

/// gymnasium's screen, in its own units.
const SCREEN: (f64, f64) = (600.0, 400.0);
const WHITE: [u8; 3] = [255, 255, 255];
const BLACK: [u8; 3] = [0, 0, 0];

/// A white frame drawn on in gymnasium's coordinates: x right, y up, 600 x 400.
struct Canvas {
    frame: Frame,
    scale: (f64, f64),
}

impl Canvas {
    fn new(width: u32, height: u32) -> Canvas {
        Canvas {
            frame: Frame {
                width,
                height,
                rgb: WHITE.repeat(width as usize * height as usize),
            },
            scale: (width as f64 / SCREEN.0, height as f64 / SCREEN.1),
        }
    }

    /// Paints the pixel whose centre is at (px, py), in frame pixels, y down.
    fn paint(&mut self, px: i64, py: i64, colour: [u8; 3]) {
        let (w, h) = (self.frame.width as i64, self.frame.height as i64);
        if (0..w).contains(&px) && (0..h).contains(&py) {
            let at = ((py * w + px) * 3) as usize;
            self.frame.rgb[at..at + 3].copy_from_slice(&colour);
        }
    }

    /// A point in gymnasium's units as frame pixels (y flipped, as gymnasium flips it).
    fn to_pixels(&self, (x, y): (f64, f64)) -> (f64, f64) {
        (x * self.scale.0, (SCREEN.1 - y) * self.scale.1)
    }

    /// A filled convex polygon.
    fn polygon(&mut self, points: &[(f64, f64)], colour: [u8; 3]) {
        let p: Vec<(f64, f64)> = points.iter().map(|&q| self.to_pixels(q)).collect();
        let (x0, x1) = bounds(p.iter().map(|q| q.0));
        let (y0, y1) = bounds(p.iter().map(|q| q.1));
        // The winding (flipped by the y flip) decides which side of each edge is inside.
        let area: f64 = edges(&p).map(|(a, b)| a.0 * b.1 - b.0 * a.1).sum();
        for py in y0.floor() as i64..=y1.ceil() as i64 {
            for px in x0.floor() as i64..=x1.ceil() as i64 {
                let c = (px as f64 + 0.5, py as f64 + 0.5);
                let inside = edges(&p).all(|(a, b)| {
                    let cross = (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0);
                    cross * area.signum() >= 0.0
                });
                if inside {
                    self.paint(px, py, colour);
                }
            }
        }
    }

    fn circle(&mut self, centre: (f64, f64), radius: f64, colour: [u8; 3]) {
        let (cx, cy) = self.to_pixels(centre);
        let (rx, ry) = (radius * self.scale.0, radius * self.scale.1);
        for py in (cy - ry).floor() as i64..=(cy + ry).ceil() as i64 {
            for px in (cx - rx).floor() as i64..=(cx + rx).ceil() as i64 {
                let (dx, dy) = ((px as f64 + 0.5 - cx) / rx, (py as f64 + 0.5 - cy) / ry);
                if dx * dx + dy * dy <= 1.0 {
                    self.paint(px, py, colour);
                }
            }
        }
    }

    /// A line one pixel wide (at least), sampled every half pixel.
    fn line(&mut self, from: (f64, f64), to: (f64, f64), colour: [u8; 3]) {
        let (a, b) = (self.to_pixels(from), self.to_pixels(to));
        let n = (2.0 * (b.0 - a.0).abs().max((b.1 - a.1).abs()))
            .ceil()
            .max(1.0) as usize;
        for i in 0..=n {
            let t = i as f64 / n as f64;
            let (x, y) = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
            self.paint(x.floor() as i64, y.floor() as i64, colour);
        }
    }
}

fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    })
}

fn edges(p: &[(f64, f64)]) -> impl Iterator<Item = ((f64, f64), (f64, f64))> + '_ {
    p.iter()
        .zip(p.iter().cycle().skip(1))
        .map(|(a, b)| (*a, *b))
}

/// `(x, y)` rotated by `angle` (radians, counter-clockwise), then moved by `by`.
fn rotated(points: &[(f64, f64)], angle: f64, by: (f64, f64)) -> Vec<(f64, f64)> {
    let (s, c) = angle.sin_cos();
    points
        .iter()
        .map(|&(x, y)| (x * c - y * s + by.0, x * s + y * c + by.1))
        .collect()
}

/// gymnasium's `CartPoleEnv.render`: x_threshold 2.4, pole half-length 0.5.
pub fn cartpole(state: &SimState, width: u32, height: u32) -> Result<Frame> {
    let [x, _, theta, _] = classic_state::<4>("CartPole-v1", state)?;
    let mut canvas = Canvas::new(width, height);
    let scale = SCREEN.0 / (2.0 * 2.4);
    let (pole_width, pole_length) = (10.0, scale * 1.0);
    let (cart_width, cart_height) = (50.0, 30.0);
    let cart_x = x * scale + SCREEN.0 / 2.0;
    let cart_y = 100.0;
    let axle_offset = cart_height / 4.0;
    let (l, r, t, b) = (
        -cart_width / 2.0,
        cart_width / 2.0,
        cart_height / 2.0,
        -cart_height / 2.0,
    );
    let cart: Vec<_> = [(l, b), (l, t), (r, t), (r, b)]
        .iter()
        .map(|&(px, py)| (px + cart_x, py + cart_y))
        .collect();
    canvas.polygon(&cart, BLACK);
    let (l, r, t, b) = (
        -pole_width / 2.0,
        pole_width / 2.0,
        pole_length - pole_width / 2.0,
        -pole_width / 2.0,
    );
    let axle = (cart_x, cart_y + axle_offset);
    let pole = rotated(&[(l, b), (l, t), (r, t), (r, b)], -theta, axle);
    canvas.polygon(&pole, [202, 152, 101]);
    canvas.circle(axle, pole_width / 2.0, [129, 132, 203]);
    canvas.line((0.0, cart_y), (SCREEN.0, cart_y), BLACK);
    Ok(canvas.frame)
}

/// gymnasium's `MountainCarEnv.render`: the hill `sin(3x) * 0.45 + 0.55` on [-1.2, 0.6], the
/// car tilted with the slope, the flag at 0.5.
pub fn mountaincar(state: &SimState, width: u32, height: u32) -> Result<Frame> {
    let [position, _] = classic_state::<2>("MountainCar-v0", state)?;
    let (min, max, goal) = (-1.2, 0.6, 0.5);
    let hill = |x: f64| (3.0 * x).sin() * 0.45 + 0.55;
    let scale = SCREEN.0 / (max - min);
    let mut canvas = Canvas::new(width, height);
    let curve: Vec<(f64, f64)> = (0..100)
        .map(|i| {
            let x = min + (max - min) * i as f64 / 99.0;
            ((x - min) * scale, hill(x) * scale)
        })
        .collect();
    for pair in curve.windows(2) {
        canvas.line(pair[0], pair[1], BLACK);
    }
    let (car_width, car_height, clearance) = (40.0, 20.0, 10.0);
    let angle = (3.0 * position).cos();
    let at = ((position - min) * scale, clearance + hill(position) * scale);
    let (l, r, t, b) = (-car_width / 2.0, car_width / 2.0, car_height, 0.0);
    canvas.polygon(
        &rotated(&[(l, b), (l, t), (r, t), (r, b)], angle, at),
        BLACK,
    );
    for side in [1.0, -1.0] {
        let wheel = rotated(&[(side * car_width / 4.0, 0.0)], angle, at)[0];
        canvas.circle(wheel, car_height / 2.5, [128, 128, 128]);
    }
    let flag_x = (goal - min) * scale;
    let flag_y1 = hill(goal) * scale;
    let flag_y2 = flag_y1 + 50.0;
    canvas.line((flag_x, flag_y1), (flag_x, flag_y2), BLACK);
    canvas.polygon(
        &[
            (flag_x, flag_y2),
            (flag_x, flag_y2 - 10.0),
            (flag_x + 25.0, flag_y2 - 5.0),
        ],
        [204, 204, 0],
    );
    Ok(canvas.frame)
}

fn classic_state<const N: usize>(env: &'static str, state: &SimState) -> Result<[f64; N]> {
    match state {
        SimState::Classic { state } if state.len() == N => Ok(std::array::from_fn(|i| state[i])),
        SimState::Classic { state } => Err(pofd_core::Error::StateShape {
            env,
            what: "state",
            expected: N,
            got: state.len(),
        }
        .into()),
        other => Err(pofd_core::Error::StateKind {
            env,
            expected: "classic",
            got: other.kind(),
        }
        .into()),
    }
}
