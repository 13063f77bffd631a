"""The reference-gait design pipeline (`stridelab gait design/show/plot`): parameters
(`params`), the transcribed program (`problem`) with its impact map (`impact`), starting points
(`start`), the SLSQP driver (`solver`), the independent dense re-check (`check`), the
multi-start design (`design`), figures (`plot`) and the commands (`cli`). What it produces is a
`stridelab.controllers.reference_gait.ReferenceGait` file."""
