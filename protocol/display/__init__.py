"""The participant's display: a local web page served by the session (docs/running-a-study.md).

`settings` (the validated [display] table), `slot` (the control loop's latest state), `scene`
(what each trial phase shows), `hub` (what the session publishes and the page answers), `server`
(starts the page's own process), `pages` (the page and its WebSocket, in that process), `mirror`
(that process's copy of the scene, and the trial's frames), `link` and `affinity` (the pipes and
the CPUs between the two processes), `frames` (what the page drew, per trial),
`desk` (ratings answered on the page or typed at the console, journalled once each).
"""
