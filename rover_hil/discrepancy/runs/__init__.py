"""The discrepancy workflow on whole run logs (``rover-hil discrepancy LOG --kind run``):
`log` reads a run log, `replay` runs it open loop through the harness's own boards, plant
and sensor models, `fit` fits the soil and rover effects, `diagnostics` holds the
time-series checks, `workflow` the procedure and its acceptance rules, `outputs` what is
written."""
