"""The discrepancy workflow on whole run logs (``rover-hil discrepancy LOG --kind run``):
`log` reads a run log, `replay` runs it open loop through the harness's own boards, plant
and sensor models, `fit` fits the soil and rover effects, `diagnostics` holds the
time-series checks, `localise` where the residuals are, `candidates` each effect's fits
and the acceptance rules, `workflow` the procedure (its docstring states the rules),
`outputs` what is written."""
