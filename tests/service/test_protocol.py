"""The protocol's encoders: every reply is JSON, whatever it holds."""

from __future__ import annotations

import json
import math

from control.errors import InvalidRequestError
from service.protocol import encode_reply, error_reply


def test_a_reply_that_cannot_be_encoded_is_answered_internal_with_the_reason() -> None:
    """An infinite number in an error's details (a refusal that once got no reply at all)
    or an object that is not JSON: the reply is ``internal`` and names what failed."""
    for bad in (
        error_reply(InvalidRequestError("far away", field="poses[0]", distance=math.inf)),
        {"ok": True, "value": object()},
    ):
        msg = json.loads(encode_reply(bad))
        assert msg["ok"] is False and msg["error"]["code"] == "internal"
        assert "could not be encoded" in msg["error"]["message"]
        assert msg["error"]["details"]["type"] in ("ValueError", "TypeError")


def test_an_ordinary_reply_is_encoded_as_it_is() -> None:
    reply = {"ok": True, "t": 1.5, "events": [{"seq": 1}]}
    assert json.loads(encode_reply(reply)) == reply
