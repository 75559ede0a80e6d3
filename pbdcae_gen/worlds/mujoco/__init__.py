"""The MuJoCo world: scene.py (MJCF from SceneParams), world.py (ClothWorld, the step API),
success.py (the fold test on the cloth's vertices), operator.py (the scripted operator)."""
