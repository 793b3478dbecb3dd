"""Following the tuned hand through its folds where two rest poses exist (the paper
model's bistable palm-up band): continuation and fold bracketing (branches), and the
fine grid columns that keep the lookup on the right side of a snap (fold_columns)."""
