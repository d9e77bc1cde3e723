//! Writes the PAE figures of docs/PAE.md from the shipped models and clips (not a check: it is `#[ignore]`d
//! and run on purpose): `cargo test --release -p phasewise --test pae_figures -- --ignored`
//! writes `docs/figures/pae/*.png`.

use std::path::PathBuf;

use phasewise::models::pae::{Pae, PartCache};
use phasewise::nn::Mode;
use phasewise::plot::{Chart, Figure, LineStyle, Series};
use phasewise::train::pae::dominant_frequency;

mod pae_support;

use pae_support::{clip, model, root};

fn out(name: &str) -> PathBuf {
    let d = root().join("docs/figures/pae");
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

#[test]
#[ignore]
fn write_pae_figures() {
    // Loss curves.
    let mut fig = Figure::new(1, 3).title("PAE training loss (MSE, cm/frame squared)");
    for parts in [1, 2, 5] {
        let rows =
            phasewise::train::common::read_loss_csv(&root().join(format!("assets/models/pae-{parts}part/loss.csv")))
                .unwrap();
        let steps: Vec<f64> = rows.iter().map(|r| r.0 as f64).collect();
        let loss: Vec<f64> = rows.iter().map(|r| r.1).collect();
        let (vs, vl): (Vec<f64>, Vec<f64>) = rows.iter().filter_map(|r| r.2.map(|v| (r.0 as f64, v))).unzip();
        fig.push(
            Chart::new(format!("{parts} part(s)"))
                .x_label("step")
                .y_label("loss")
                .log_y(true)
                .add(Series::line("train", &steps, &loss))
                .add(Series::line("test split", &vs, &vl)),
        );
    }
    fig.write_png(out("loss.png")).unwrap();

    let m5 = model(5);
    let walk = clip(&m5, "dataset-1_walk_normal_001.bvh");

    // Input vs reconstruction: the 5-part left leg, window centred on the middle frame of the walk.
    let k = walk.part_names.iter().position(|n| n == "left_leg").unwrap();
    let pt = &m5.0.parts[k];
    let (t, c) = (pt.t, pt.c);
    let centre = walk.frames / 2;
    let mut x = vec![0.0f32; c * t];
    for ch in 0..c {
        for w in 0..t {
            x[ch * t + w] = walk.inputs[k][ch * walk.frames + centre + w - t / 2];
        }
    }
    Pae::prepare_input(&mut x, t);
    let mut cache = PartCache::default();
    pt.forward(&m5.1, &x, 1, &mut cache, Mode::Eval, true);
    let mut fig = Figure::new(2, 2).title("5-part left leg, walk: input (solid) vs reconstruction (dashed)");
    // Channel 3 j + i is joint j's velocity along axis i: the first and the last (foot end) joint of the part.
    let last = c / 3 - 1;
    let picks = [(0, 0), (0, 1), (last, 0), (last, 1)];
    for (j, i) in picks {
        let ch = 3 * j + i;
        fig.push(
            Chart::new(format!("part joint {j} v{}", ["x", "y", "z"][i]))
                .x_label("frame in window")
                .y_label("cm/frame")
                .add(Series::line_y("input", &x[ch * t..(ch + 1) * t]))
                .add(Series::line_y("reconstruction", &cache.output[ch * t..(ch + 1) * t]).style(LineStyle::Dashed)),
        );
    }
    fig.write_png(out("reconstruction.png")).unwrap();

    // Phase manifolds of every part over the walk (dominant channel).
    let mut fig = Figure::new(1, 5).title("walk: phase manifold (A cos 2piS, A sin 2piS), dominant channel");
    for (k, name) in walk.part_names.iter().enumerate() {
        let (ch, _) = dominant_frequency(&walk, k);
        let m = walk.channels;
        let (xs, ys): (Vec<f32>, Vec<f32>) = (0..walk.frames)
            .map(|f| {
                let (a, s) = (walk.labels.amp[k][f * m + ch], walk.labels.shift[k][f * m + ch]);
                (a * (std::f32::consts::TAU * s).cos(), a * (std::f32::consts::TAU * s).sin())
            })
            .unzip();
        fig.push(Chart::new(format!("{name} ch{ch}")).equal_aspect(true).add(Series::line(name.clone(), &xs, &ys)));
    }
    fig.write_png(out("manifold_walk.png")).unwrap();

    // F and A of each part over time: walk, run, left-hand wave.
    let clips = [
        ("walk", "dataset-1_walk_normal_001.bvh"),
        ("run", "dataset-2_run_normal_001.bvh"),
        ("wave left hand", "dataset-2_wave-left-hand_normal_001.bvh"),
    ];
    let mut fig = Figure::new(3, 2).title("5 parts: amplitude (sum over channels) and frequency (dominant channel)");
    for (label, file) in clips {
        let ph = clip(&m5, file);
        let m = ph.channels;
        let mut amp_chart = Chart::new(format!("{label}: amplitude")).x_label("frame").y_label("A");
        let mut f_chart = Chart::new(format!("{label}: frequency")).x_label("frame").y_label("Hz");
        for (k, name) in ph.part_names.iter().enumerate() {
            let (ch, _) = dominant_frequency(&ph, k);
            let a: Vec<f32> = (0..ph.frames).map(|f| ph.labels.amp[k][f * m..(f + 1) * m].iter().sum()).collect();
            let fr: Vec<f32> = (0..ph.frames).map(|f| ph.labels.freq[k][f * m + ch]).collect();
            amp_chart = amp_chart.add(Series::line_y(name.clone(), &a));
            f_chart = f_chart.add(Series::line_y(name.clone(), &fr));
        }
        fig.push(amp_chart);
        fig.push(f_chart);
    }
    fig.write_png(out("amp_freq_walk_run_wave.png")).unwrap();
}
