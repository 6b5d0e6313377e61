"""What a step costs, what it sends, and what the reproduction costs on a cluster: the
parts of benchmarks/cluster_cost.py (docs/cluster.md)."""
