"""Reports made from the wheel model and the plant, as data and figures.

- `paper`: the paper's figures 4, 5, 6 and 10 reproduced (columns for a CSV, a plot).
- `traction`: what a traction-control run did, from the plant's ground-truth log:
  metrics, the Fig. 12 picture, the other panels and a summary table.
"""
