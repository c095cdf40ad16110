"""The Breakout stack (paper Figs. 5-6): the episodes, the frame models, object positions, the experiment."""
