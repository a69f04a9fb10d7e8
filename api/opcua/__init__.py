"""The tracking sessions over OPC UA, for machine-control and SCADA systems (asyncua).

The address space, in the namespace ``urn:roadheader-planner`` (docs/deployment.md has the
table)::

    Objects/Roadheaders/<name>               one object per ROADHEADER_OPCUA_MACHINES entry
        MeasuredPose/X_m, Y_m, Heading_deg   the measured pose, written by the client
        MeasuredPose/Sequence                writing it runs one tracking step
        Command/LeftWheel_rpm, RightWheel_rpm, V_m_per_step, Turn_deg_per_step, Sequence
        Status, LastFault, SessionId
        StartCorrection(X_m, Y_m, Heading_deg) -> SessionId, Relocalise(Sequence, X_m, Y_m,
        Heading_deg), Cancel()

The modules: ``nodes`` (the address space and its engineering units), ``machine`` (one machine
over the HTTP service's ``SessionService``), ``faults`` (errors as status codes and
``LastFault`` texts), ``bindings`` (which session each machine runs, for a restart),
``security`` (the policies, the trusted clients, no session over policy None unless allowed),
``server`` (asyncua's server and the write hook) and ``run`` (``roadheader opcua`` and the
lifespan beside HTTP). ``api.main`` and ``api.cli`` import this package only when it is used.
"""
