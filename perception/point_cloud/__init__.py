"""Perception from the robot camera's RGB-D frame: a world-frame point cloud, the table plane
removed, clusters as estimated objects, and the obstacles the planner avoids."""
