"""The simulated world behind ``arm_sim``: the pybullet plant, sensor models, drives' safety."""
