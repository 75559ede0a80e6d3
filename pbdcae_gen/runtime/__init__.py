"""The policy at run time: Policy (frame -> joints) with its encoder backends, and the closed-loop rollout."""
