"""Dataset exports: the learner's pairs CSV, the HumanML3D text layout and the KIT-ML layout."""
