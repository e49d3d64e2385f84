"""Who may do what at the console: roles, users and their passphrases, tokens, sessions, the sign-in limit.

Pure standard library, at the bottom of the layers: the loop checks roles and the control lease on every
signed command (:mod:`console.sim.lease`), the REST API and the viewer authenticate with the same users.
"""
