"""Message content of the MAVLink link: which standard messages carry the plant's state and
the controller's commands, their field semantics, rates and the generic carrier.

The binding's `[mavlink]` section (`section`) says which messages; `vehicle` is the state
vocabulary and its derivations, `geodetic` the local-tangent-plane origin, `sensors` the
readings derived from the state, `state_maps` and `command_maps` the field semantics,
`carrier` the generic carrier, `plant` and `controller` the two ends. Who the peers are and
how bytes move is not here (`codec.MavlinkCodec`, the links).
"""
