"""Security of the OPC UA server: Basic256Sha256 with a certificate; None only when allowed.

With ``opcua_certificate_path`` and ``opcua_private_key_path`` the server offers Basic256Sha256
(SignAndEncrypt and Sign); ``opcua_allow_insecure`` adds policy None; neither is a settings
error, so an unencrypted server is never the silent default. ``opcua_trusted_clients_path``
limits the clients to those whose certificate (or its CA) is in that directory (``trust_only``).

Offering no None endpoint is not enough with asyncua 2.1: every secure channel opens with
policy None (a client asks for the endpoints on it, as OPC UA allows), and asyncua's server
then also accepts CreateSession and ActivateSession on that channel, so a client that skips
the endpoint check reads and writes in clear text (tests/api/test_opcua.py shows it refused).
``refuse_sessions_without_security`` closes that gap for one server: on its channels a session
request over policy None is answered ``BadSecurityPolicyRejected``.
"""

from __future__ import annotations

import weakref
from pathlib import Path
from typing import Any

from asyncua import ua
from asyncua.common.utils import ServiceError
from asyncua.crypto.security_policies import SecurityPolicyNone
from asyncua.crypto.truststore import TrustStore
from asyncua.crypto.validator import CertificateValidator, CertificateValidatorOptions
from asyncua.server.internal_server import InternalServer
from asyncua.server.server import Server
from asyncua.server.uaprocessor import UaProcessor
from asyncua.ua.object_ids import ObjectIds
from asyncua.ua.status_codes import StatusCodes
from asyncua.ua.uatypes import Int32

from api.settings import Settings, SettingsError

SECURE = [
    ua.SecurityPolicyType.Basic256Sha256_SignAndEncrypt,
    ua.SecurityPolicyType.Basic256Sha256_Sign,
]
SESSION_REQUESTS = frozenset(
    ua.NodeId(Int32(i))
    for i in (
        ObjectIds.CreateSessionRequest_Encoding_DefaultBinary,
        ObjectIds.ActivateSessionRequest_Encoding_DefaultBinary,
    )
)
_SECURE_ONLY: weakref.WeakSet[InternalServer] = weakref.WeakSet()


def security_policies(settings: Settings) -> list[ua.SecurityPolicyType]:
    """Basic256Sha256 with a certificate; None only with ``opcua_allow_insecure``."""
    has_key = settings.opcua_private_key_path is not None  # the settings pair it with a cert
    policies = list(SECURE) if has_key else []
    if settings.opcua_allow_insecure:
        policies.append(ua.SecurityPolicyType.NoSecurity)
    if not policies:
        raise SettingsError(
            "invalid settings: ROADHEADER_OPCUA_CERTIFICATE_PATH and _PRIVATE_KEY_PATH are "
            "needed for Basic256Sha256 (or ROADHEADER_OPCUA_ALLOW_INSECURE=true for no security)"
        )
    return policies


async def trust_only(server: Server, directory: Path) -> None:
    """Accept sessions only from clients whose certificate (or its CA) is in ``directory``,
    within its validity, for this client's application URI and for client use."""
    if not directory.is_dir():
        raise SettingsError(
            f"invalid settings: ROADHEADER_OPCUA_TRUSTED_CLIENTS_PATH ({directory}): "
            "not a directory"
        )
    store = TrustStore([directory], [])
    await store.load()
    options = (
        CertificateValidatorOptions.TRUSTED_VALIDATION | CertificateValidatorOptions.PEER_CLIENT
    )
    server.set_certificate_validator(CertificateValidator(options, store))


def refuse_sessions_without_security(server: Server) -> None:
    """Refuse sessions over policy None on ``server``'s channels (see the module docstring)."""
    _install_guard()
    _SECURE_ONLY.add(server.iserver)


def _install_guard() -> None:
    if getattr(UaProcessor, "_roadheader_guard", False):
        return
    original = UaProcessor._process_message

    async def guarded(self: UaProcessor, typeid: ua.NodeId, *args: Any) -> Any:
        if (
            typeid in SESSION_REQUESTS
            and self.iserver in _SECURE_ONLY
            and self._connection.security_policy.URI == SecurityPolicyNone.URI
        ):
            raise ServiceError(StatusCodes.BadSecurityPolicyRejected)
        return await original(self, typeid, *args)  # type: ignore[no-untyped-call]

    UaProcessor._process_message = guarded  # type: ignore[method-assign]
    UaProcessor._roadheader_guard = True  # type: ignore[attr-defined]
