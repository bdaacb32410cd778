"""The operator view in the browser (:class:`~nvp_hri.feedback.web.server.OperatorView`)."""
