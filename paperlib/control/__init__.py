"""The control stack: environments, networks, models, the actor-critic, rollouts, critic targets, experiments."""
