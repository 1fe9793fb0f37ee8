"""Training and evaluation: datasets on disk, model files, the train/describe/evaluate flows."""
