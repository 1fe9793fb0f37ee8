"""Training and evaluation services: datasets on disk, model files, the train/describe/evaluate flows."""
