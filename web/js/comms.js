// Operator comms panel: the session's channels (unread counts, history since the session
// started, a send box) and push-to-talk voice between browsers over WebRTC (a mesh per channel),
// both through the portal's authenticated comms websocket (/api/comms/{sid}/ws).
//
//   import { mountComms } from "/static/js/comms.js";
//   const comms = mountComms(document.querySelector("#side"), { sid, user });
//   …  comms.close();

import { get, reconnecting } from "./api.js";
import { el } from "./ui.js";

const LEVEL_SPEAKING = 0.02; // audio level (0…1) above which a peer shows as speaking

function ensureStyles() {
  if (document.querySelector('link[data-comms-css]')) return;
  document.head.append(el("link", { rel: "stylesheet", href: "/static/css/comms.css", "data-comms-css": "1" }));
}

function timeOf(iso) {
  const d = new Date(iso);
  return Number.isNaN(d.getTime()) ? "" : d.toLocaleTimeString([], { hour12: false });
}

function meter(label) {
  return el("span.comms-meter", { role: "meter", "aria-label": label, "aria-valuemin": "0", "aria-valuemax": "1", "aria-valuenow": "0" },
    el("span.comms-meter-bar"));
}

function setMeter(node, level) {
  const v = Math.max(0, Math.min(1, level || 0));
  node.setAttribute("aria-valuenow", v.toFixed(3));
  node.firstChild.style.width = `${Math.round(Math.sqrt(v) * 100)}%`;
}

/** The comms websocket with reconnect; onMessage(obj), onStatus("open" | "closed" | "refused", why). */
function openSocket(sid, onMessage, onStatus) {
  return reconnecting(() => `/api/comms/${sid}/ws`, {
    onOpen: () => onStatus("open"),
    onText: (text) => {
      let msg = null;
      try { msg = JSON.parse(text); } catch { return; }
      onMessage(msg);
    },
    onStatus,
  });
}

/** Why the microphone could not be had, in words a trainee can act on. Browsers give the
 * microphone to secure contexts only (https, or localhost): on another PC over plain http
 * `navigator.mediaDevices` does not exist at all. */
function micProblem(err) {
  if (!window.isSecureContext) {
    return "voice needs https on other PCs: start the test bed with --tls-self-signed";
  }
  const name = err && err.name;
  if (name === "NotAllowedError" || name === "SecurityError") {
    return "microphone permission refused (allow it for this site in the browser)";
  }
  if (name === "NotFoundError" || name === "OverconstrainedError") return "no microphone found";
  if (name === "NotReadableError") return "the microphone is in use or cannot be opened";
  if (!navigator.mediaDevices?.getUserMedia) return "this browser gives no microphone access";
  return `no microphone (${name || err})`;
}

/** Push-to-talk voice on one channel: a peer connection to every other member. */
class Voice {
  constructor(send, ui) {
    this.send = send;
    this.ui = ui;
    this.rtc = { iceServers: [] };
    this.channel = null;
    this.talk = false;
    this.me = null;
    this.peers = new Map(); // peer id → {pc, user, talk, audio, pending: [], node, meter}
    this.stream = null;
    this.track = null;
    this.micProblem = null; // why the microphone could not be had (shown while listen-only)
    this.pressed = false;
    this.ctx = null;
    this.analyser = null;
    this.timer = null;
  }

  async join(channel, talk) {
    this.leave(false);
    this.channel = channel;
    this.talk = talk;
    this.micProblem = null;
    if (talk && !this.track) {
      try {
        if (!navigator.mediaDevices?.getUserMedia) throw new TypeError("no mediaDevices");
        this.stream = await navigator.mediaDevices.getUserMedia({ audio: { echoCancellation: true, noiseSuppression: true } });
        this.track = this.stream.getAudioTracks()[0];
        this.track.enabled = false; // silent until push-to-talk
        this.localLevel();
      } catch (err) {
        this.micProblem = micProblem(err);
        this.ui.voiceStatus(`${this.micProblem} (listening only)`);
        this.talk = false;
      }
    }
    this.send({ type: "voice_join", channel });
    this.timer = setInterval(() => this.levels(), 150);
  }

  leave(tell = true) {
    if (tell && this.channel) this.send({ type: "voice_leave" });
    for (const id of [...this.peers.keys()]) this.drop(id);
    this.channel = null;
    this.setPtt(false);
    clearInterval(this.timer);
    this.timer = null;
  }

  stopMic() {
    if (this.stream) for (const t of this.stream.getTracks()) t.stop();
    this.stream = null;
    this.track = null;
    if (this.ctx) this.ctx.close().catch(() => {});
    this.ctx = null;
    this.analyser = null;
  }

  localLevel() {
    try {
      this.ctx = new AudioContext();
      const src = this.ctx.createMediaStreamSource(this.stream);
      this.analyser = this.ctx.createAnalyser();
      this.analyser.fftSize = 512;
      src.connect(this.analyser);
    } catch {
      this.analyser = null;
    }
  }

  setPtt(on) {
    on = Boolean(on) && this.talk && this.track !== null && this.channel !== null;
    if (on === this.pressed) return;
    this.pressed = on;
    if (this.track) this.track.enabled = on;
    if (on && this.ctx && this.ctx.state === "suspended") this.ctx.resume().catch(() => {});
    if (this.channel) this.send({ type: "ptt", on });
    this.ui.ptt(on);
  }

  // -- signalling -------------------------------------------------------------------------------
  onJoined(msg) {
    this.me = msg.you;
    // the reason the microphone could not be had stays in view (it is why this is listen-only)
    const why = this.micProblem ? `: ${this.micProblem}` : "";
    this.ui.voiceStatus(`in voice on ${msg.channel}${this.talk ? "" : ` (listening only${why})`}`);
    for (const p of msg.peers) this.connect(p, true);
  }

  onPeerJoined(msg) {
    this.connect(msg.peer, false);
  }

  onPeerLeft(msg) {
    this.drop(msg.peer);
  }

  onLeft(msg) {
    for (const id of [...this.peers.keys()]) this.drop(id);
    if (msg.reason) this.ui.voiceStatus(msg.reason);
  }

  connect(peer, initiator) {
    const pc = new RTCPeerConnection(this.rtc);
    const entry = { pc, user: peer.user, talk: peer.talk, ptt: peer.ptt, pending: [], level: 0, remote: false };
    entry.node = this.ui.addPeer(peer);
    this.peers.set(peer.id, entry);
    pc.onicecandidate = (ev) => {
      if (ev.candidate) this.send({ type: "rtc", to: peer.id, data: { candidate: ev.candidate.toJSON() } });
    };
    pc.ontrack = (ev) => {
      const stream = ev.streams[0] || new MediaStream([ev.track]);
      entry.audio = el("audio", { autoplay: true, hidden: true });
      entry.audio.srcObject = stream;
      entry.node.append(entry.audio);
      entry.audio.play().catch(() => {});
    };
    pc.onconnectionstatechange = () => this.ui.peerState(peer.id, pc.connectionState);
    if (initiator) {
      const tr = pc.addTransceiver("audio", { direction: "sendrecv" });
      if (this.track && this.talk) tr.sender.replaceTrack(this.track);
      pc.createOffer()
        .then((offer) => pc.setLocalDescription(offer))
        .then(() => this.send({ type: "rtc", to: peer.id, data: { sdp: pc.localDescription.toJSON() } }))
        .catch((err) => console.warn("voice offer failed", err));
    }
  }

  async onRtc(msg) {
    const entry = this.peers.get(msg.from);
    if (!entry) return;
    const { pc } = entry;
    const data = msg.data || {};
    try {
      if (data.sdp) {
        await pc.setRemoteDescription(data.sdp);
        entry.remote = true;
        for (const c of entry.pending.splice(0)) await pc.addIceCandidate(c);
        if (data.sdp.type === "offer") {
          const tr = pc.getTransceivers()[0];
          if (tr) {
            tr.direction = "sendrecv";
            if (this.track && this.talk) await tr.sender.replaceTrack(this.track);
          }
          await pc.setLocalDescription(await pc.createAnswer());
          this.send({ type: "rtc", to: msg.from, data: { sdp: pc.localDescription.toJSON() } });
        }
      } else if (data.candidate) {
        if (entry.remote) await pc.addIceCandidate(data.candidate);
        else entry.pending.push(data.candidate);
      }
    } catch (err) {
      console.warn("voice signalling failed", err);
    }
  }

  onPtt(msg) {
    const entry = this.peers.get(msg.peer);
    if (entry) { entry.ptt = msg.on; this.ui.peerPtt(msg.peer, msg.on); }
  }

  drop(id) {
    const entry = this.peers.get(id);
    if (!entry) return;
    entry.pc.close();
    if (entry.audio) entry.audio.srcObject = null;
    this.peers.delete(id);
    this.ui.removePeer(id);
  }

  // -- levels and stats -------------------------------------------------------------------------
  levels() {
    if (this.analyser) {
      const buf = new Float32Array(this.analyser.fftSize);
      this.analyser.getFloatTimeDomainData(buf);
      let sum = 0;
      for (const x of buf) sum += x * x;
      this.ui.localLevel(this.pressed ? Math.sqrt(sum / buf.length) : 0);
    }
    for (const [id, entry] of this.peers) {
      let level = 0;
      for (const r of entry.pc.getReceivers()) {
        for (const s of r.getSynchronizationSources ? r.getSynchronizationSources() : []) {
          if (performance.timeOrigin + performance.now() - s.timestamp < 500) level = Math.max(level, s.audioLevel || 0);
        }
      }
      entry.level = level;
      this.ui.peerLevel(id, level, level > LEVEL_SPEAKING || entry.ptt);
    }
  }

  /** inbound-rtp audio statistics per peer: [{peer, user, bytesReceived, packetsReceived, audioLevel, totalAudioEnergy}]. */
  async stats() {
    const out = [];
    for (const [id, entry] of this.peers) {
      const report = await entry.pc.getStats();
      report.forEach((s) => {
        if (s.type === "inbound-rtp" && s.kind === "audio") {
          out.push({
            peer: id, user: entry.user, state: entry.pc.connectionState,
            bytesReceived: s.bytesReceived || 0, packetsReceived: s.packetsReceived || 0,
            audioLevel: s.audioLevel || 0, totalAudioEnergy: s.totalAudioEnergy || 0,
          });
        }
      });
    }
    return out;
  }
}

/**
 * Mount the comms panel into `container` for session `sid`.
 * Returns {close(), select(channelId), send(text), voice, channels()}.
 */
export function mountComms(container, { sid, user } = {}) {
  ensureStyles();
  const state = { channels: [], selected: null, me: user || null, loaded: new Set(), last: {} };
  const status = el("span.comms-status", { role: "status" }, "connecting…");
  const list = el("ul.comms-channels", { "aria-label": "channels" });
  const log = el("ol.comms-log", { "aria-live": "polite", "aria-label": "messages" });
  const input = el("input.comms-input", { type: "text", maxlength: "4000", "aria-label": "Message", placeholder: "Message", autocomplete: "off" });
  const sendBtn = el("button", { type: "submit" }, "Send");
  const form = el("form.comms-send", { onsubmit: (ev) => { ev.preventDefault(); handle.send(input.value); } }, input, sendBtn);
  const formNote = el("p.comms-note", { hidden: true });
  const voiceBtn = el("button#comms-voice-join", { type: "button" }, "Join voice");
  const ptt = el("button#comms-ptt.comms-ptt", { type: "button", disabled: true, "aria-pressed": "false" }, "Push to talk");
  const myLevel = meter("my microphone level");
  const voiceStatus = el("span.comms-voice-status", { role: "status" }, "voice off");
  const peers = el("ul.comms-peers", { "aria-label": "voice participants" });
  const account = el("details.comms-account", {}, el("summary", {}, "XMPP account"), el("div.comms-account-body", {}, "…"));
  const root = el("section#comms-panel.comms", { "aria-label": "comms" },
    el("header.comms-head", {}, el("strong", {}, "Comms"), status),
    list, log, form, formNote,
    el("div.comms-voice", {}, voiceBtn, ptt, myLevel, voiceStatus),
    peers, account);
  container.append(root);

  const ui = {
    voiceStatus: (text) => { voiceStatus.textContent = text; },
    ptt: (on) => { ptt.classList.toggle("on", on); ptt.setAttribute("aria-pressed", String(on)); },
    localLevel: (level) => setMeter(myLevel, level),
    addPeer: (p) => {
      const node = el("li", { dataset: { peer: p.id, user: p.user, state: "new" } },
        el("span.comms-peer-name", {}, p.user), p.talk ? null : el("span.comms-tag", {}, "listening"), meter(`${p.user} audio level`));
      peers.append(node);
      return node;
    },
    removePeer: (id) => peers.querySelector(`[data-peer="${id}"]`)?.remove(),
    peerState: (id, s) => { const n = peers.querySelector(`[data-peer="${id}"]`); if (n) n.dataset.state = s; },
    peerPtt: (id, on) => { const n = peers.querySelector(`[data-peer="${id}"]`); if (n) n.dataset.ptt = String(on); },
    peerLevel: (id, level, speaking) => {
      const n = peers.querySelector(`[data-peer="${id}"]`);
      if (!n) return;
      setMeter(n.querySelector(".comms-meter"), level);
      n.classList.toggle("speaking", speaking);
    },
  };

  const sock = openSocket(sid, (m) => onMessage(m), (s, why) => {
    status.dataset.status = s;
    if (s === "open") status.textContent = "connected";
    else if (s === "refused") status.textContent = `refused: ${why}`;
    else status.textContent = "reconnecting…";
    if (s !== "open" && voice.channel) voice.leave(false);
  });
  const voice = new Voice((obj) => sock.send(obj), ui);

  const channelOf = (id) => state.channels.find((c) => c.id === id);

  function renderChannels() {
    list.replaceChildren(...state.channels.filter((c) => c.listen).map((c) => {
      const unread = el("span.unread", { hidden: !c.unread, "aria-label": `${c.unread} unread` }, String(c.unread || ""));
      return el("li", {},
        el("button.comms-channel", {
          type: "button", dataset: { channel: c.id }, "aria-current": c.id === state.selected ? "true" : null,
          title: c.room, onclick: () => handle.select(c.id),
        }, c.title, c.talk ? null : el("span.comms-tag", {}, "listen only"), unread));
    }));
    const ch = channelOf(state.selected);
    const talk = Boolean(ch && ch.talk);
    input.disabled = !talk;
    sendBtn.disabled = !talk;
    formNote.hidden = talk || !ch;
    formNote.textContent = ch && !talk ? "You may listen on this channel but not talk." : "";
    voiceBtn.textContent = voice.channel ? `Leave voice (${voice.channel})` : "Join voice";
    voiceBtn.disabled = !ch;
    ptt.disabled = !(voice.channel && voice.talk);
  }

  function addLine(m) {
    if (log.querySelector(`[data-id="${m.id}"]`)) return;
    const mine = state.me && m.sender === state.me.name;
    log.append(el(`li${mine ? ".mine" : ""}`, { dataset: { id: m.id, via: m.via } },
      el("span.time", {}, timeOf(m.sent_at)), el("span.sender", {}, m.sender),
      m.via === "xmpp" ? el("span.comms-tag", { title: "sent from an XMPP client" }, "xmpp") : null,
      el("span.body", {}, m.body)));
    log.scrollTop = log.scrollHeight;
  }

  function markRead(channel, upto) {
    if (!upto) return;
    state.last[channel] = Math.max(state.last[channel] || 0, upto);
    sock.send({ type: "read", channel, upto });
  }

  async function loadHistory(channel) {
    log.replaceChildren();
    try {
      const rows = await get(`/api/comms/${sid}/channels/${channel}/messages`);
      if (state.selected !== channel) return;
      for (const m of rows) addLine(m);
      if (rows.length) markRead(channel, rows[rows.length - 1].id);
    } catch (err) {
      log.append(el("li.error", {}, err.reason || String(err)));
    }
  }

  function onMessage(m) {
    switch (m.type) {
      case "hello":
        state.me = m.me;
        voice.rtc = m.rtc || { iceServers: [] };
        account.hidden = !(m.xmpp && m.xmpp.available);
        root.dataset.xmpp = m.xmpp && m.xmpp.available ? "on" : "off";
        if (m.xmpp && !m.xmpp.available) status.title = m.xmpp.reason;
        state.channels = m.channels;
        if (!channelOf(state.selected)?.listen) state.selected = (m.channels.find((c) => c.listen) || {}).id || null;
        renderChannels();
        if (state.selected) { loadHistory(state.selected); channelOf(state.selected).unread = 0; renderChannels(); }
        root.dataset.ready = "true";
        break;
      case "channels":
        state.channels = m.channels;
        if (!channelOf(state.selected)?.listen) {
          state.selected = (m.channels.find((c) => c.listen) || {}).id || null;
          if (state.selected) loadHistory(state.selected); else log.replaceChildren();
        }
        renderChannels();
        break;
      case "message": {
        const ch = channelOf(m.channel);
        if (m.channel === state.selected) { addLine(m); markRead(m.channel, m.id); }
        else if (ch && (!state.me || m.sender !== state.me.name)) { ch.unread = (ch.unread || 0) + 1; renderChannels(); }
        break;
      }
      case "error":
        formNote.hidden = false;
        formNote.textContent = `refused (${m.status}): ${m.reason}`;
        break;
      case "voice_joined": voice.onJoined(m); renderChannels(); break;
      case "voice_peer_joined": voice.onPeerJoined(m); break;
      case "voice_peer_left": voice.onPeerLeft(m); break;
      case "voice_left": voice.onLeft(m); break;
      case "rtc": voice.onRtc(m); break;
      case "ptt": voice.onPtt(m); break;
      default: break;
    }
  }

  // push-to-talk: hold the button (pointer or Space/Enter key)
  const down = (ev) => { ev.preventDefault(); voice.setPtt(true); };
  const up = () => voice.setPtt(false);
  ptt.addEventListener("pointerdown", down);
  ptt.addEventListener("pointerup", up);
  ptt.addEventListener("pointerleave", up);
  ptt.addEventListener("pointercancel", up);
  ptt.addEventListener("keydown", (ev) => { if ((ev.key === " " || ev.key === "Enter") && !ev.repeat) down(ev); });
  ptt.addEventListener("keyup", (ev) => { if (ev.key === " " || ev.key === "Enter") up(); });
  window.addEventListener("blur", up);

  voiceBtn.addEventListener("click", async () => {
    if (voice.channel) { voice.leave(); voice.stopMic(); ui.voiceStatus("voice off"); renderChannels(); return; }
    const ch = channelOf(state.selected);
    if (!ch) return;
    ui.voiceStatus("joining…");
    await voice.join(ch.id, ch.talk);
    renderChannels();
  });

  account.addEventListener("toggle", async () => {
    if (!account.open) return;
    const body = account.querySelector(".comms-account-body");
    try {
      const a = await get("/api/comms/xmpp-account");
      const room = channelOf(state.selected)?.room;
      body.replaceChildren(
        el("div", {}, "JID ", el("code", {}, a.jid)),
        el("div", {}, "Password ", el("code", {}, a.password)),
        el("div", {}, "Server ", el("code", {}, `${a.host}:${a.port}`),
          a.tls ? " (STARTTLS required)" : " (plain, no TLS: loopback only)"),
        a.tls && a.fingerprint_sha256
          ? el("div.comms-fingerprint", {}, "Certificate SHA-256 ", el("code", {}, a.fingerprint_sha256))
          : null,
        el("div", {}, "Nickname in rooms: your account name ", el("code", {}, a.jid.split("@")[0])),
        room ? el("div", {}, "This channel ", el("code", {}, room)) : null);
    } catch (err) {
      body.textContent = err.reason || String(err);
    }
  });

  const handle = {
    voice,
    channels: () => state.channels.map((c) => ({ ...c })),
    select(id) {
      const ch = channelOf(id);
      if (!ch || !ch.listen) return false;
      state.selected = id;
      ch.unread = 0;
      renderChannels();
      loadHistory(id);
      return true;
    },
    send(text) {
      const body = String(text || "").trim();
      if (!body || !state.selected) return false;
      const ok = sock.send({ type: "send", channel: state.selected, body, ref: Date.now() });
      if (ok) input.value = "";
      return ok;
    },
    close() {
      voice.leave();
      voice.stopMic();
      sock.close();
      window.removeEventListener("blur", up);
      root.remove();
    },
  };
  return handle;
}
