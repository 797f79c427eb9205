"""Motion data: BVH, rotations, the model's joint features, kinematics (no FastAPI, no torch)."""
