"""The stages as separate processes, on one host or several, over Zenoh in ROS 2's format
(``rmw_zenoh``): :mod:`.wire` (key expressions, attachments, liveliness tokens, CDR), :mod:`.bus`
(a node's session), :mod:`.nodes` (``nvp-hri node ...``) and :mod:`.remote` (the stage backends the
interaction loop uses to reach them)."""
