// The login page: POST /api/auth/login sets the session cookie, then on to ?next= or the lobby.

import { post } from "../api.js";
import { $ } from "../ui.js";

const form = $("#login-form");
form.addEventListener("submit", async (ev) => {
  ev.preventDefault();
  const error = $("#login-error");
  error.hidden = true;
  const button = form.querySelector("button");
  button.disabled = true;
  try {
    await post("/api/auth/login", { name: $("#name").value.trim(), password: $("#password").value }, { redirect: false });
    const next = new URLSearchParams(location.search).get("next");
    location.assign(next && next.startsWith("/") && !next.startsWith("//") ? next : "/lobby");
  } catch (err) {
    error.textContent = err.status === 401 ? "Wrong name or password, or the account is disabled." : err.reason;
    error.hidden = false;
  } finally {
    button.disabled = false;
  }
});
$("#name").focus();
