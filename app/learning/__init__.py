"""Pure learning code: HMM bank, motion language module, n-gram model, k-best search.

Arrays and hyperparameters in, arrays, floats and fitted objects out; nothing here touches
files, sessions or settings.
"""
