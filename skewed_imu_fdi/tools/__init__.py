"""Research and benchmark harnesses: evaluate (the paper's experiments), campaign and field
(fault campaigns), compensation_report, bench, bench_memory, bench_node, soak, and the demos.
Nothing in the runtime package imports them; some start nodes (live_demo, bench_node, soak)."""
