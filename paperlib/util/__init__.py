"""Infrastructure with no reinforcement learning in it: counter-based random streams, atomic result files."""
