"""The rover's physics behind the boards, and its process.

- `rover`: the 25 kg four-wheel rover (bogie or rigid chassis) on a terrain, stepped at a
  fixed rate with the wheel–soil model of `rover_hil.wheel`; `suspension`, `terrain`.
- `channel`: the boards ↔ plant contract (the only part the boards import);
  `server`: its plant side; `sensing`: what the body's sensors read; `truth`: the
  ground-truth log; `build`: a rover from a terrain spec and a model file.
- ``python -m rover_hil.plant`` (`__main__`): the plant as its own process.
"""
