//! The adjacency network (docs/reference-notes.md#adjacency): matrix marking, cell discovery
//! order, full tables and buffers, contrastive training on a corridor, the manager loss's
//! gradient against finite differences, no allocation after creation, and determinism.

// Index loops read like the formulas they check.
#![allow(clippy::needless_range_loop)]

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

#[global_allocator]
static ALLOC: counting_alloc::Counting = counting_alloc::Counting;

#[path = "support/gradcheck.rs"]
mod gradcheck;

use counting_alloc::{count, snapshot};
use gradcheck::{assert_gradient, central_differences, mlp_forward, to_f64};
use ites::ites::adjacency::Adjacency;
use ites::ites::config::AdjacencyConfig;
use ites::math::Rng;
use ites::nn::Mlp;

fn cfg(max_cells: usize, epochs: usize, trajectory_capacity: usize) -> AdjacencyConfig {
    AdjacencyConfig {
        max_cells,
        hidden: vec![16, 16],
        embedding: 8,
        lr: 2e-4,
        epochs,
        batch: 16,
        discretization: 1.0,
        margin_pos: 1.0,
        margin_neg: 1.2,
        trajectory_capacity,
    }
}

fn walk(adj: &mut Adjacency, points: &[f32], gd: usize) {
    adj.begin_trajectory(&points[..gd]).unwrap();
    for p in points[gd..].chunks(gd) {
        adj.push(p).unwrap();
    }
}

#[test]
fn marking_covers_exactly_the_pairs_within_c_minus_1_steps() {
    let mut init = Rng::stream(1, "init.adjacency");
    let mut shuffle = Rng::stream(1, "adjacency.shuffle");
    let mut adj = Adjacency::new(&cfg(50, 1, 100), 1, 4, &mut init);
    // A walk over cells 0..=7, c = 3: cells within 2 steps of each other are adjacent.
    let path: Vec<f32> = (0..8).map(|k| k as f32 + 0.3).collect();
    walk(&mut adj, &path, 1);
    let rep = adj.update_and_train(3, &mut shuffle);
    assert_eq!((rep.trajectories, rep.steps, rep.new_cells, rep.cells), (1, 8, 8, 8));
    // Pairs (i, i+1) for i < 7 and (i, i+2) for i < 6.
    assert_eq!(rep.new_edges, 7 + 6);
    assert_eq!(rep.pairs, 28);
    for p in 0..8 {
        assert_eq!(adj.cell(p), &[p as i32], "discovery order along the walk");
    }
    for p in 0..50usize {
        for q in 0..50 {
            let want = (p == q) || (p < 8 && q < 8 && p.abs_diff(q) <= 2);
            assert_eq!(adj.adjacent(p, q), want as u8, "adj[{p}][{q}]");
        }
    }
    assert_eq!(adj.buffered(), (0, 0), "the buffer is cleared");

    // The matrix persists; a later trajectory only adds edges. A one-step trajectory
    // contributes nothing (no pair, no cell); the walk back from 9 to 7 registers 9 and 8 in
    // that order (8 is new only now).
    walk(&mut adj, &[42.0], 1);
    walk(&mut adj, &[9.0, 8.0, 7.0], 1);
    let rep = adj.update_and_train(3, &mut shuffle);
    assert_eq!((rep.trajectories, rep.steps, rep.new_cells, rep.cells), (2, 4, 2, 10));
    assert_eq!((adj.cell(8), adj.cell(9)), (&[9][..], &[8][..]));
    assert_eq!(adj.cell_of(&[42.0]), None);
    assert_eq!(adj.cell_of(&[8.9]), Some(8));
    // New edges 9–8, 9–7 and 8–7 (cell indices 8–9, 8–7, 9–7).
    assert_eq!(rep.new_edges, 3);
    assert_eq!((adj.adjacent(8, 9), adj.adjacent(8, 7), adj.adjacent(7, 9)), (1, 1, 1));
    assert_eq!(adj.adjacent(6, 8), 0);
    assert_eq!(adj.adjacent(6, 9), 0);
    assert_eq!(adj.adjacent(0, 2), 1, "old edges stay");
}

#[test]
fn cells_are_numpy_rounded_tuples_in_discovery_order() {
    let mut init = Rng::stream(2, "init.adjacency");
    let mut shuffle = Rng::stream(2, "adjacency.shuffle");
    let mut c = cfg(50, 1, 100);
    c.discretization = 2.0;
    let mut adj = Adjacency::new(&c, 2, 4, &mut init);
    // ag·2 = (6.4, 2.5), (1.2, −1.5), (−3.0, 0.5), (5.0, 0.8), (0.8, 6.4): half to even rounds
    // 2.5 → 2, −1.5 → −2 and 0.5 → 0.
    let path = [3.2f32, 1.25, 0.6, -0.75, -1.5, 0.25, 2.5, 0.4, 0.4, 3.2];
    walk(&mut adj, &path, 2);
    // Each point again, in reverse: no new cell.
    let mut back = path;
    for k in 0..5 {
        back[2 * k..2 * k + 2].copy_from_slice(&path[8 - 2 * k..10 - 2 * k]);
    }
    walk(&mut adj, &back, 2);
    let rep = adj.update_and_train(2, &mut shuffle);
    assert_eq!(rep.cells, 5);
    let want: [[i32; 2]; 5] = [[6, 2], [1, -2], [-3, 0], [5, 1], [1, 6]];
    for (i, w) in want.iter().enumerate() {
        assert_eq!(adj.cell(i), w, "cell {i}");
    }
    // c = 2: only consecutive steps are adjacent; the reverse walk adds no new edge.
    assert_eq!(rep.new_edges, 4);
    assert_eq!(adj.adjacent(0, 1), 1);
    assert_eq!(adj.adjacent(0, 2), 0);
}

#[test]
fn full_table_and_full_buffer_drop_and_count() {
    let mut init = Rng::stream(3, "init.adjacency");
    let mut shuffle = Rng::stream(3, "adjacency.shuffle");
    let mut adj = Adjacency::new(&cfg(4, 1, 6), 1, 4, &mut init);
    // Six cells through a table of four, c = 2: pairs (3,4) and (4,5) cannot be marked.
    walk(&mut adj, &[0.0, 1.0, 2.0, 3.0, 4.0, 5.0], 1);
    assert_eq!(adj.buffered(), (6, 1));
    // The buffer (6 goals) is full: this episode and its steps are dropped.
    walk(&mut adj, &[7.0, 8.0], 1);
    assert_eq!(adj.buffered(), (6, 1));
    let rep = adj.update_and_train(2, &mut shuffle);
    assert_eq!((rep.cells, rep.new_cells, rep.dropped_pairs, rep.dropped_steps), (4, 4, 2, 2));
    assert_eq!(rep.new_edges, 3);
    assert_eq!(adj.adjacent(2, 3), 1);
    assert_eq!(adj.cell_of(&[4.0]), None);

    // After the refresh recording resumes; an episode filling the buffer is truncated.
    walk(&mut adj, &[3.0, 2.0, 1.0, 0.0, 1.0, 2.0, 3.0, 4.0], 1);
    assert_eq!(adj.buffered(), (6, 1));
    let rep = adj.update_and_train(3, &mut shuffle);
    assert_eq!((rep.steps, rep.dropped_steps, rep.dropped_pairs, rep.new_cells), (6, 2, 0, 0));
    // 3–1 and 2–0 are new (two steps apart), the rest existed.
    assert_eq!(rep.new_edges, 2);
    assert_eq!(adj.adjacent(3, 1), 1);
    assert_eq!(adj.adjacent(0, 2), 1);
    assert_eq!(adj.adjacent(0, 3), 0);
    // Wrong lengths are errors.
    assert!(adj.push(&[1.0, 2.0]).is_err());
    assert!(adj.begin_trajectory(&[]).is_err());
}

fn embed_all(adj: &mut Adjacency, n: usize) -> Vec<Vec<f32>> {
    (0..n)
        .map(|k| {
            let mut e = vec![0.0f32; 8];
            adj.embed(&[k as f32], &mut e);
            e
        })
        .collect()
}

fn dist(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f32>().sqrt()
}

#[test]
fn training_separates_neighbours_from_far_cells_on_a_corridor() {
    // A corridor of 20 cells walked back and forth with c = 3: cells up to 2 apart are
    // adjacent. After training, embedding distances separate them (thresholds below).
    let mut c = cfg(64, 150, 200);
    c.lr = 1e-3;
    c.hidden = vec![32, 32];
    let mut init = Rng::stream(4, "init.adjacency");
    let mut shuffle = Rng::stream(4, "adjacency.shuffle");
    let mut adj = Adjacency::new(&c, 1, 8, &mut init);
    let fwd: Vec<f32> = (0..20).map(|k| k as f32).collect();
    let bwd: Vec<f32> = (0..20).rev().map(|k| k as f32).collect();
    walk(&mut adj, &fwd, 1);
    walk(&mut adj, &bwd, 1);
    let rep = adj.update_and_train(3, &mut shuffle);
    assert_eq!((rep.cells, rep.pairs), (20, 190));
    assert_eq!(rep.batches, 150 * 12);
    assert!(rep.last_epoch_loss < 0.2 * rep.first_epoch_loss, "{rep:?}");
    let steps = adj.net().adam_steps();

    let e = embed_all(&mut adj, 20);
    // Per gap |i − j|: the largest and the smallest embedding distance.
    let mut range = [(f32::MAX, 0.0f32); 20];
    for i in 0..20 {
        for j in i + 1..20 {
            let d = dist(&e[i], &e[j]);
            let r = &mut range[j - i];
            *r = (r.0.min(d), r.1.max(d));
        }
    }
    let near_max = range[1].1.max(range[2].1);
    let far_min = range[4..].iter().fold(f32::MAX, |m, r| m.min(r.0));
    eprintln!(
        "corridor: loss {:.4} → {:.4}; gap 1–2 max {near_max:.3}, gap 3 [{:.3}, {:.3}], gap ≥ 4 min {far_min:.3}",
        rep.first_epoch_loss, rep.last_epoch_loss, range[3].0, range[3].1
    );
    // Thresholds: every adjacent pair within margin_pos + 0.05, every pair ≥ 4 apart beyond
    // margin_neg, and the non-adjacent gap-3 pairs beyond margin_pos.
    assert!(near_max < c.margin_pos + 0.05, "adjacent cells up to {near_max} apart");
    assert!(far_min > c.margin_neg, "cells ≥ 4 apart as close as {far_min}");
    assert!(range[3].0 > c.margin_pos, "gap-3 cells as close as {}", range[3].0);

    // The optimiser persists: a refresh with no new data continues from the same Adam state.
    let rep2 = adj.update_and_train(3, &mut shuffle);
    assert_eq!(rep2.steps, 0);
    assert_eq!(adj.net().adam_steps(), steps + 150 * 12);
}

/// The A-net in `f64` from the `f32` parameters, for one row.
fn reference_embed(net: &Mlp, x: &[f64]) -> Vec<f64> {
    mlp_forward(net.spec(), &to_f64(net.params()), x, 1)
}

fn reference_manager_loss(net: &Mlp, ag: &[f64], u: &[f64], gd: usize, margin: f64) -> f64 {
    let n = ag.len() / gd;
    let mut total = 0.0;
    for r in 0..n {
        let x = &ag[r * gd..(r + 1) * gd];
        let y: Vec<f64> = x.iter().zip(&u[r * gd..(r + 1) * gd]).map(|(a, b)| a + b).collect();
        let (ea, es) = (reference_embed(net, x), reference_embed(net, &y));
        let d = ea.iter().zip(&es).map(|(p, q)| (p - q + 1e-6).powi(2)).sum::<f64>().sqrt();
        total += (d - margin).max(0.0);
    }
    total / n as f64
}

#[test]
fn manager_loss_gradient_matches_finite_differences() {
    let gd = 2;
    let n = 12;
    let mut c = cfg(32, 3, 100);
    c.hidden = vec![24, 24];
    let mut init = Rng::stream(5, "init.adjacency");
    let mut adj = Adjacency::new(&c, gd, n, &mut init);
    let mut env = Rng::stream(5, "env");
    let ag: Vec<f32> = (0..n * gd).map(|_| env.range_f32(-5.0, 5.0)).collect();
    let u: Vec<f32> = (0..n * gd).map(|_| env.range_f32(-8.0, 8.0)).collect();
    let grads_before = adj.net().grads().to_vec();
    let mut du = vec![0.0f32; n * gd];
    let loss = adj.manager_loss(&ag, &u, n, &mut du);
    assert_eq!(adj.net().grads(), &grads_before[..], "no A-net parameter gradient (same maths, less work)");

    let net = adj.net().clone();
    let ag64 = to_f64(&ag);
    let mut u64v = to_f64(&u);
    let want = reference_manager_loss(&net, &ag64, &u64v, gd, 1.1);
    assert!((loss as f64 - want).abs() < 1e-4 * want.max(1.0), "loss {loss} vs f64 {want}");
    let active = (0..n).filter(|&r| du[r * gd..(r + 1) * gd].iter().any(|&v| v != 0.0)).count();
    assert!(active > 0 && active < n, "want some rows above and some below the margin, {active}/{n} active");
    let numeric =
        central_differences(&mut u64v, |_| 1e-6, |u| reference_manager_loss(&net, &ag64, u, gd, 1.1));
    let worst = assert_gradient("manager loss", &du, &numeric, 1e-4, 1e-3, 1e-3);
    eprintln!("manager loss {loss:.5}, {active}/{n} rows active, worst relative error {worst:.2e}");
}

#[test]
fn no_allocation_after_creation_and_exact_memory_bytes() {
    let c = cfg(40, 2, 300);
    let (gd, q) = (2, 16);
    let before = snapshot().live;
    let mut init = Rng::stream(6, "init.adjacency");
    let mut adj = Adjacency::new(&c, gd, q, &mut init);
    let live = snapshot().live - before;
    assert_eq!(live as usize, Adjacency::memory_bytes(&c, gd, q));

    let mut shuffle = Rng::stream(6, "adjacency.shuffle");
    let mut env = Rng::stream(6, "env");
    let ag = [0.5f32; 32];
    let u = [1.5f32; 32];
    let mut du = [0.0f32; 32];
    let (rep, n) = count(|| {
        let mut last = None;
        for _ in 0..3 {
            for _ in 0..4 {
                let mut p = [env.range_f32(-4.0, 4.0), env.range_f32(-4.0, 4.0)];
                adj.begin_trajectory(&p).unwrap();
                for _ in 0..100 {
                    p[0] += env.range_f32(-0.7, 0.7);
                    p[1] += env.range_f32(-0.7, 0.7);
                    adj.push(&p).unwrap();
                }
            }
            last = Some(adj.update_and_train(5, &mut shuffle));
            adj.manager_loss(&ag[..q * gd], &u[..q * gd], q, &mut du[..q * gd]);
            adj.manager_loss(&ag[..2 * gd], &u[..2 * gd], 2, &mut du[..2 * gd]);
        }
        let _ = adj.digest();
        last
    });
    let rep = rep.unwrap();
    assert!(rep.cells > 10 && rep.dropped_steps > 0, "{rep:?}");
    assert_eq!(n, 0, "allocations after creation");
}

fn run(seed: u64) -> (u64, Vec<u32>) {
    let mut c = cfg(64, 3, 400);
    c.hidden = vec![16];
    let mut init = Rng::stream(seed, "init.adjacency");
    let mut shuffle = Rng::stream(seed, "adjacency.shuffle");
    let mut env = Rng::stream(77, "env");
    let mut adj = Adjacency::new(&c, 2, 8, &mut init);
    let mut losses = Vec::new();
    for _ in 0..3 {
        for _ in 0..3 {
            let mut p = [0.0f32, 0.0];
            adj.begin_trajectory(&p).unwrap();
            for _ in 0..60 {
                p[0] += env.range_f32(-0.8, 0.8);
                p[1] += env.range_f32(-0.8, 0.8);
                adj.push(&p).unwrap();
            }
        }
        let rep = adj.update_and_train(4, &mut shuffle);
        losses.push(rep.last_epoch_loss.to_bits());
        let mut du = [0.0f32; 8];
        losses.push(
            adj.manager_loss(&[0.0, 0.0, 1.0, 1.0, 2.0, -1.0, 0.5, 0.5], &[3.0; 8], 4, &mut du).to_bits(),
        );
        losses.extend(du.iter().map(|v| v.to_bits()));
    }
    (adj.digest(), losses)
}

#[test]
fn same_seed_same_digest_other_seed_differs() {
    let a = run(11);
    let b = run(11);
    let c = run(12);
    assert_eq!(a, b);
    assert_ne!(a.0, c.0);
}
