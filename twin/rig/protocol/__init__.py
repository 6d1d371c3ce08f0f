"""The rig protocol: framing, messages and the controller image, what host and board agree on.

May import: ``twin.rig`` (``RigError``) and ``controllers`` (the on-board image is packed from a
controller object). Never ``twin.rig.host`` or ``twin.rig.board``.
"""
