"""Pure motion code: BVH parsing, skeletons and forward kinematics, feature extraction.

Nothing here imports web, database or settings modules.
"""
