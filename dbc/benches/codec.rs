//! Encode and decode of every message of tractor.dbc (ns per frame).

use criterion::{Criterion, criterion_group, criterion_main};
use dbc::codec::{decode_signal, encode_message};
use dbc::messages::MESSAGES;
use dbc::{Frame, Sig, decoder};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    for msg in MESSAGES {
        let sigs: Vec<Sig> = msg
            .signals
            .iter()
            .map(|s| Sig::Value((s.min + s.max) / 2.0))
            .collect();
        let data = match encode_message(msg, &sigs) {
            Ok(d) => d,
            Err(_) => continue,
        };
        c.bench_function(&format!("encode/{}", msg.name), |b| {
            b.iter(|| encode_message(black_box(msg), black_box(&sigs)))
        });
        c.bench_function(&format!("decode/{}", msg.name), |b| {
            b.iter(|| {
                let d = black_box(&data[..msg.len]);
                msg.signals
                    .iter()
                    .map(|s| decode_signal(msg, s, d))
                    .fold(0.0, |a, s| a + s.value_or(0.0))
            })
        });
        if let Ok(frame) = Frame::extended(msg.id, &data[..msg.len]) {
            c.bench_function(&format!("generic-decode/{}", msg.name), |b| {
                b.iter(|| decoder::decode(black_box(&frame)))
            });
        }
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
