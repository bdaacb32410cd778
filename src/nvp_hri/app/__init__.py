"""The top of the house: one interaction loop (:mod:`.loop`) over the stage backends (:mod:`.stages`),
run as ``nvp-hri demo`` in the simulated cell with a scoring observer (:mod:`.demo`) and as
``nvp-hri run`` on the backends a cell file names (:mod:`.run`); what they share: the events
observers get (:mod:`.events`) and the held object kept in Γ (:mod:`.carried`); and the study's
simulated participants, each a demo run (:mod:`.participants`)."""
