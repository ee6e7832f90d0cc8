//! The c10d binding's unsafe surface (src/distributed/process_group.rs over c10d_shim.cpp): two ranks in
//! two threads of one process join a Gloo group over loopback; all-reduce averages tensors of several
//! shapes and dtypes in place (in one bucket and in one per tensor), broadcast copies rank 0's, barrier returns, and a
//! rendezvous that nobody joins fails with a message instead of hanging.

use playfusion::distributed::{ProcessGroup, World};
use std::time::Duration;
use tch::{Kind, Tensor};

fn world(rank: usize, size: usize, port: u16) -> World {
    World { rank, size, local_rank: rank, master_addr: "127.0.0.1".into(), master_port: port, agent_store: false, attempt: 0 }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

#[test]
fn two_ranks_average_broadcast_and_meet() {
    for bucket_bytes in [25 << 20, 16] {
        two_ranks(bucket_bytes);
    }
}

fn two_ranks(bucket_bytes: usize) {
    let port = free_port();
    let ranks: Vec<_> = (0..2)
        .map(|rank| {
            std::thread::spawn(move || {
                let mut group = ProcessGroup::join(&world(rank, 2, port), Duration::from_secs(60)).unwrap();
                group.bucket_bytes = bucket_bytes;
                let r = rank as f64;
                // Several shapes and two dtypes: the shim packs them into flat buckets per dtype.
                let tensors = [
                    Tensor::full([3, 4], 1.0 + r, (Kind::Float, tch::Device::Cpu)),
                    Tensor::full([5], 10.0 * r, (Kind::Float, tch::Device::Cpu)),
                    Tensor::full([2, 2], 4.0 * r, (Kind::Double, tch::Device::Cpu)),
                    Tensor::arange(6, (Kind::Float, tch::Device::Cpu)).view([2, 3]) * (r + 1.0),
                ];
                group.all_reduce_mean(&tensors, "the test's all-reduce").unwrap();
                let own = Tensor::full([7], r, (Kind::Float, tch::Device::Cpu));
                group.broadcast(std::slice::from_ref(&own), 0, "the test's broadcast").unwrap();
                group.barrier("the test's barrier").unwrap();
                (tensors, own)
            })
        })
        .collect();
    for handle in ranks {
        let (t, own) = handle.join().unwrap();
        assert!(t[0].allclose(&Tensor::full([3, 4], 1.5, (Kind::Float, tch::Device::Cpu)), 0.0, 0.0, false));
        assert!(t[1].allclose(&Tensor::full([5], 5.0, (Kind::Float, tch::Device::Cpu)), 0.0, 0.0, false));
        assert_eq!(t[2].kind(), Kind::Double);
        assert!(t[2].allclose(&Tensor::full([2, 2], 2.0, (Kind::Double, tch::Device::Cpu)), 0.0, 0.0, false));
        let expected = Tensor::arange(6, (Kind::Float, tch::Device::Cpu)).view([2, 3]) * 1.5;
        assert!(t[3].allclose(&expected, 0.0, 0.0, false), "{t:?}");
        assert_eq!(Vec::<f32>::try_from(&own).unwrap(), vec![0.0; 7], "rank 0's tensor everywhere");
    }
}

#[test]
fn a_rendezvous_nobody_joins_fails_with_a_message() {
    // Rank 1 of 2 waits for a store rank 0 never serves.
    let started = std::time::Instant::now();
    let err = match ProcessGroup::join(&world(1, 2, free_port()), Duration::from_secs(2)) {
        Ok(_) => panic!("joined a group that does not exist"),
        Err(e) => e.to_string(),
    };
    assert!(err.contains("rank 1 of 2: the rendezvous failed") && err.contains("127.0.0.1"), "{err}");
    assert!(!err.contains("Exception raised from"), "the C++ stack is cut from the message: {err}");
    assert!(started.elapsed() < Duration::from_secs(30), "took {:?}", started.elapsed());
}
