-- mod_uastb_chat: the test bed's chat rules, enforced by the chat XMPP server itself.
--
-- Part of uastb (comms.chat). Loaded on the chat VirtualHost and on its MUC component:
--   * rooms: an occupant's voice is decided at the moment of joining, from the room's voice
--     list (the room-config field "uastb#voice", which the portal's bridge keeps in step with
--     the session's seats): a member not on it enters as a visitor, so there is no moment in
--     which a listen-only member can speak; when the list changes, occupants' roles follow at
--     once. A room without a list gives nobody voice.
--   * nicknames: in a room your nickname is your account name (nodeprep'd); owners and
--     admins (the bridge) are exempt. Nobody can take another user's nick.
--   * bodies: a groupchat body over uastb_chat_max_body characters, or one holding DEL or C1
--     control characters, is refused with the limit named, never cut.
--   * private messages: to a room occupant, and between accounts of the host, are refused
--     (the channels are the recorded way to talk).

local st = require "util.stanza";
local jid = require "util.jid";
local nodeprep = require "util.encodings".stringprep.nodeprep;

local max_body = module:get_option_number("uastb_chat_max_body", 4000);
local VOICE_FIELD = "uastb#voice";

local function body_problem(body)
	local n = utf8.len(body);
	if n and n > max_body then
		return ("a message is at most %d characters (this one has %d): not sent"):format(max_body, n);
	end
	-- XML already excludes the other C0 controls; DEL is \127, C1 is U+0080..U+009F (\194\128..\194\159)
	if body:find("\127", 1, true) or body:find("\194[\128-\159]") then
		return "control characters are not allowed in a message: not sent";
	end
end

if module:get_host_type() == "component" then
	local function exempt(room, real_jid)
		local affiliation = room:get_affiliation(real_jid);
		return affiliation == "owner" or affiliation == "admin";
	end

	local function nick_problem(room, real_jid, occupant_nick)
		if exempt(room, real_jid) then return nil; end
		local node = jid.node(real_jid);
		local nick = jid.resource(occupant_nick) or "";
		if node == nil or nodeprep(nick) ~= node then
			return ("in the test bed's rooms your nickname is your account name: join as %s"):format(node or "?");
		end
	end

	local function voice_of(room)
		return room._data.uastb_voice or {};
	end

	module:hook("muc-occupant-pre-join", function(event)
		local room, stanza, occupant = event.room, event.stanza, event.occupant;
		local problem = nick_problem(room, stanza.attr.from, occupant.nick);
		if problem then
			event.origin.send(st.error_reply(stanza, "cancel", "not-acceptable", problem, room.jid));
			return true;
		end
		if occupant.role == "participant" and not voice_of(room)[jid.bare(stanza.attr.from)] then
			occupant.role = "visitor";
		end
	end, 5);

	module:hook("muc-occupant-pre-change", function(event)
		local room, stanza = event.room, event.stanza;
		if event.orig_occupant.nick == event.dest_occupant.nick then return; end
		local problem = nick_problem(room, stanza.attr.from, event.dest_occupant.nick);
		if problem then
			event.origin.send(st.error_reply(stanza, "cancel", "not-acceptable", problem, room.jid));
			return true;
		end
	end, 5);

	module:hook("muc-config-form", function(event)
		local list = {};
		for j in pairs(voice_of(event.room)) do table.insert(list, j); end
		table.sort(list);
		table.insert(event.form, {
			name = VOICE_FIELD;
			type = "jid-multi";
			label = "Members with voice (set by the test bed from the session's seats)";
			value = list;
		});
	end, -100);

	module:hook("muc-config-submitted/"..VOICE_FIELD, function(event)
		local room, voice = event.room, {};
		for _, j in ipairs(event.value or {}) do voice[jid.bare(j)] = true; end
		room._data.uastb_voice = voice;
		for _, occupant in room:each_occupant() do
			if occupant.role == "participant" or occupant.role == "visitor" then
				local want = voice[occupant.bare_jid] and "participant" or "visitor";
				if occupant.role ~= want then
					room:set_role(true, occupant.nick, want, "voice follows the session's seats");
				end
			end
		end
	end);

	module:hook("muc-occupant-groupchat", function(event)
		local body = event.stanza:get_child_text("body");
		local problem = body and body_problem(body);
		if problem then
			event.origin.send(st.error_reply(event.stanza, "modify", "not-acceptable", problem));
			return true;
		end
	end, 10);

	module:hook("message/full", function(event)
		local stanza = event.stanza;
		local t = stanza.attr.type;
		if t == "error" or t == "groupchat" then return; end
		event.origin.send(st.error_reply(stanza, "cancel", "policy-violation",
			"private messages are off in the test bed: talk on the channel (it is recorded)"));
		return true;
	end, 10);
else
	local function direct(event)
		local stanza = event.stanza;
		local t = stanza.attr.type;
		if t == "error" or t == "groupchat" then return; end
		local from, to = stanza.attr.from, stanza.attr.to;
		if from == nil or jid.host(from) ~= module.host then return; end -- from a room or the server
		if jid.bare(from) == jid.bare(to) then return; end -- between one's own clients
		event.origin.send(st.error_reply(stanza, "cancel", "policy-violation",
			"direct messages between accounts are off in the test bed: talk on a session channel (it is recorded)"));
		return true;
	end
	module:hook("message/bare", direct, 10);
	module:hook("message/full", direct, 10);
end
