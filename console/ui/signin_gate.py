"""Signing in to the viewer: nothing of the scene reaches a browser that has not signed in.

viser has no sign-in of its own, and it sends the whole scene and panel to every websocket it accepts. So
the gate stands in front of the viewer's HTTP server (the ``process_request`` hook of its websocket server,
as :mod:`console.ui.origin` does for the ``Origin`` check):

- the page itself (``/``) without a valid session cookie is a sign-in form instead (unless the console
  was started with ``--open-viewing``, when such a browser may watch as an observer). The form posts to the
  REST API's ``POST /api/session`` (a user and passphrase, or a token), which sets the cookie and sends the
  browser back here; ``/?token=...`` (the address ``serve`` prints) signs in with the token directly;
  ``/signout`` ends the session;
- a websocket handshake without a valid cookie is refused (401), so no state leaks to a stranger.

Each accepted websocket's actor (user, role) is known to the viewer's callbacks through
:data:`CURRENT_ACTOR` (set around viser's handler for that connection; the tasks viser starts for its
messages inherit it), so the console signs every command a browser sends with who sent it.
"""

from __future__ import annotations

import contextvars
import html
import http
import weakref
from http.cookies import SimpleCookie
from urllib.parse import parse_qs, urlsplit

from console.auth.roles import Actor
from console.auth.signin import SESSION_S, Authenticator, SignInRefused

#: The actor of the websocket whose messages are being handled (None outside one).
CURRENT_ACTOR: contextvars.ContextVar[Actor | None] = contextvars.ContextVar("console_actor", default=None)
#: Pages that are the viewer's page (viser serves its index for them).
PAGE_PATHS = frozenset({"/", "/index.html"})
#: The sign-in form's own address (the console's page shows it too until a browser signs in).
SIGNIN_PATH = "/signin"
#: A browser watching under ``--open-viewing`` without signing in: it sees everything and may do nothing,
#: not even the e-stop, which is every signed-in role's (its role is none of the roles).
GUEST = Actor("guest", "guest", "browser")


class SignInGate:
    def __init__(
        self, auth: Authenticator, viewer_port: int, api_port: int, public_api_url: str | None = None
    ):
        self.auth = auth
        #: Cookies are a host's, whatever the port: the name carries the viewer's port so that two
        #: consoles on one host do not sign each other's browsers out.
        self.cookie_name = f"console_session_{viewer_port}"
        self.api_port = api_port
        self.public_api_url = public_api_url.rstrip("/") if public_api_url else None
        self._actors: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self.refused = 0

    # the cookie --------------------------------------------------------------------------------------
    def set_port(self, viewer_port: int) -> None:
        """The viewer's port once it listens (a port 0 asked for is known only then)."""
        self.cookie_name = f"console_session_{viewer_port}"

    def cookie(self, session_id: str, secure: bool = False) -> dict:
        """Keyword arguments of Starlette's ``set_cookie`` for a session (the REST sign-in sets it)."""
        return {"key": self.cookie_name, "value": session_id, "max_age": int(SESSION_S), "path": "/",
                "httponly": True, "samesite": "lax", "secure": secure}  # fmt: skip

    def _session_of(self, request) -> str | None:
        raw = request.headers.get("Cookie")
        if not raw:
            return None
        jar: SimpleCookie = SimpleCookie()
        try:
            jar.load(raw)
        except Exception:
            return None
        morsel = jar.get(self.cookie_name)
        return None if morsel is None else morsel.value

    def actor_of(self, connection) -> Actor | None:
        return self._actors.get(connection)

    # the hook ----------------------------------------------------------------------------------------
    def process_request(self, connection, request):
        """None to let viser answer; a response of its own otherwise (see the module)."""
        path, _, query = request.path.partition("?")
        session = self._session_of(request)
        if request.headers.get("Upgrade", "").lower() == "websocket":
            return self._handshake(connection, session)
        if path == "/signout":
            if session:
                self.auth.sign_out(session)
            return self._redirect(connection, "/", clear=True)
        if path == SIGNIN_PATH:  # the form itself, always: a guest of --open-viewing signs in here
            return self._page(connection, request, parse_qs(query).get("signin_error", [""])[0])
        if path not in PAGE_PATHS:
            return None  # viser's scripts and styles: public files, no state in them
        token = parse_qs(query).get("token", [None])[0]
        if token:
            try:
                session_id, _actor = self.auth.sign_in(_address(connection), token=token)
            except SignInRefused as exc:
                return self._page(connection, request, exc.reason)
            return self._redirect(connection, "/", session_id=session_id, secure=_https(request))
        if session and self.auth.session(session) is not None:
            return None
        error = parse_qs(query).get("signin_error", [""])[0]
        if self.auth.open_viewing and not error:  # a guest watches; a failed sign-in sees the form again
            return None
        return self._page(connection, request, error)

    def _handshake(self, connection, session: str | None):
        """A websocket: accepted with its actor (a guest observer under --open-viewing), else 401."""
        actor = self.auth.session(session, via="browser") if session else None
        if actor is None and self.auth.open_viewing:
            actor = GUEST
        if actor is None:
            self.refused += 1
            refusal = "sign in first: open the console's page\n"
            return connection.respond(http.HTTPStatus.UNAUTHORIZED, refusal)
        self._actors[connection] = actor
        return None

    # answers -----------------------------------------------------------------------------------------
    def _redirect(self, connection, to: str, *, session_id: str | None = None, clear: bool = False,
                  secure: bool = False):  # fmt: skip
        response = connection.respond(http.HTTPStatus.SEE_OTHER, "")
        response.headers["Location"] = to
        if session_id is not None:
            flags = "; Secure" if secure else ""
            response.headers["Set-Cookie"] = (f"{self.cookie_name}={session_id}; Max-Age={int(SESSION_S)}; "
                                              f"Path=/; HttpOnly; SameSite=Lax{flags}")  # fmt: skip
        elif clear:
            response.headers["Set-Cookie"] = f"{self.cookie_name}=; Max-Age=0; Path=/; HttpOnly; SameSite=Lax"
        return response

    def _page(self, connection, request, error: str = ""):
        response = connection.respond(http.HTTPStatus.OK, signin_page(self.api_base(request), error))
        del response.headers["Content-Type"]
        response.headers["Content-Type"] = "text/html; charset=utf-8"
        response.headers["Cache-Control"] = "no-store"
        return response

    def api_base(self, request) -> str:
        """The REST API as the browser reaches it: ``--public-api-url``, else this host at the API's port."""
        if self.public_api_url:
            return self.public_api_url
        host = urlsplit("//" + (request.headers.get("Host") or "127.0.0.1")).hostname or "127.0.0.1"
        host = f"[{host}]" if ":" in host else host
        return f"{'https' if _https(request) else 'http'}://{host}:{self.api_port}"


def _address(connection) -> str:
    try:
        return str(connection.remote_address[0])
    except Exception:
        return "?"


def _https(request) -> bool:
    return request.headers.get("X-Forwarded-Proto", "").lower() == "https"


def signin_page(api_base: str, error: str = "") -> str:
    """The sign-in form: a user and passphrase, or a token; posted to the REST API's ``/api/session``."""
    action = html.escape(f"{api_base}/api/session", quote=True)
    note = f'<p class="error">{html.escape(error)}</p>' if error else ""
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>Sign in: telesurgery console</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<style>
 body {{ font-family: system-ui, sans-serif; background: #f4f1ee; display: grid; place-items: center;
        min-height: 100vh; margin: 0; }}
 form {{ background: white; padding: 2em; border-radius: 8px; box-shadow: 0 2px 12px #0002; width: 22em; }}
 h1 {{ font-size: 1.2em; margin-top: 0; }} label {{ display: block; margin: .8em 0 .2em; }}
 input {{ width: 100%; box-sizing: border-box; padding: .5em; }}
 button {{ margin-top: 1.2em; padding: .6em 1.4em; }}
 .error {{ color: #b00020; }} .or {{ margin: 1em 0 0; color: #666; font-size: .9em; }}
</style></head>
<body><form id="signin" method="post" action="{action}">
<h1>Telesurgery console: sign in</h1>{note}
<label for="user">User</label><input id="user" name="user" autocomplete="username">
<label for="passphrase">Passphrase</label>
<input id="passphrase" name="passphrase" type="password" autocomplete="current-password">
<p class="or">or a token (printed by <code>python -m console serve</code>, or a user's):</p>
<label for="token">Token</label><input id="token" name="token" type="password" autocomplete="off">
<input type="hidden" name="next" id="next" value="">
<button type="submit">Sign in</button>
</form>
<script>
// Back to this page after signing in, with its options (e.g. ?fixedDpr=0.5), not a past error or a token.
const query = new URLSearchParams(location.search);
query.delete("signin_error");
query.delete("token");
const rest = query.toString();
// From the form's own address (/signin), back to the console.
const path = location.pathname === "/signin" ? "/" : location.pathname;
document.getElementById("next").value = location.origin + path + (rest ? "?" + rest : "");
</script>
</body></html>
"""
