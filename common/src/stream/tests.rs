//! The streams' budgets, QoS and helpers, checked against the documented figures.

use super::*;
use crate::run::RunId;

#[test]
fn budgets_match_the_documented_figures() {
    // 70×70×10 block: 392,000 masses, 49,000 entities, at most 294,000 boundary faces.
    assert_eq!(EvolutionStream::QOS.samples_per_publisher(), 10);
    assert_eq!(
        EvolutionStream::shared_memory_bytes(392_000),
        10 * (40 + 392_000 * 12)
    );
    assert_eq!(SplitStream::QOS.samples_per_publisher(), 3 * 66 + 32 + 1);
    assert_eq!(
        TopologyStream::shared_memory_bytes(294_000),
        10 * (32 + 294_000 * 44)
    );
}

#[test]
fn loaned_payloads_are_cache_line_aligned() {
    let run = RunId::unique("stream-align");
    {
        let node = run.node("physics").unwrap();
        let stream = Stream::<EvolutionStream>::open(&node, &run).unwrap();
        let writer = stream.writer(1000).unwrap();
        for len in [1, 7, 1000] {
            let mut loan = writer.loan(len).unwrap();
            let p = loan.payload_mut().as_ptr() as usize;
            assert!(p.is_multiple_of(PAYLOAD_ALIGNMENT), "len {len}: {p:#x}");
        }
    }
    crate::run::remove_leftovers(&run);
}
