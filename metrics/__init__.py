"""nyud.metrics: the metrics the benchmark is judged by, and submission scoring."""
