"""Probe trials: the team runs live on the server and the participant pushes it with a probe disc.

``engine`` (the batched world of this process's runs), ``loop`` (the 10-steps-a-second task),
``socket`` (the WebSocket and the review replay), ``storage`` (a record file per trial),
``look`` (the canvas's colours and sizes, the videos' own).
"""
