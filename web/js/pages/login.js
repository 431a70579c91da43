// The login page: POST /api/auth/login sets the session cookie, then on to ?next= or the lobby.

import { post } from "../api.js";
import { $ } from "../ui.js";

const form = $("#login-form");
const button = form.querySelector("button");
let lockedUntil = 0; // ms epoch: after a 429, no attempt before then
let countdown = null;

/** "2 min 05 s" / "40 s" */
function wait(s) {
  const t = Math.max(0, Math.ceil(s));
  return t >= 60 ? `${Math.floor(t / 60)} min ${String(t % 60).padStart(2, "0")} s` : `${t} s`;
}

/** Too many failed logins: say how long to wait, count down, and re-enable the button then. */
function throttled(error, seconds) {
  clearInterval(countdown);
  if (seconds === null || seconds === undefined) {
    error.textContent = "Too many failed logins. Wait a while, then try again.";
    return;
  }
  lockedUntil = Date.now() + seconds * 1000;
  const tick = () => {
    const left = (lockedUntil - Date.now()) / 1000;
    if (left <= 0) {
      clearInterval(countdown);
      error.textContent = "You may try again now.";
      error.dataset.retryAfterS = "0";
      button.disabled = false;
      return;
    }
    error.textContent = `Too many failed logins. Try again in ${wait(left)}.`;
    error.dataset.retryAfterS = String(Math.ceil(left));
    button.disabled = true;
  };
  tick();
  countdown = setInterval(tick, 1000);
}

form.addEventListener("submit", async (ev) => {
  ev.preventDefault();
  if (Date.now() < lockedUntil) return;
  const error = $("#login-error");
  error.hidden = true;
  delete error.dataset.retryAfterS;
  button.disabled = true;
  try {
    await post("/api/auth/login", { name: $("#name").value.trim(), password: $("#password").value }, { redirect: false });
    const next = new URLSearchParams(location.search).get("next");
    location.assign(next && next.startsWith("/") && !next.startsWith("//") ? next : "/lobby");
  } catch (err) {
    error.hidden = false;
    if (err.status === 429) return throttled(error, err.retryAfterS);
    error.textContent = err.status === 401 ? "Wrong name or password, or the account is disabled." : err.reason;
  } finally {
    if (Date.now() >= lockedUntil) button.disabled = false;
  }
});
$("#name").focus();
