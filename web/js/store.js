// A tiny store of one page's state: the panels render from it and subscribe to the slices they
// show; the page's wiring (the live or replay websocket, its fetches) writes to it with set().
//
//   const store = createStore({ picture: null, selected: null });
//   const off = store.subscribe("selected", (id, before, state) => …);   // one key
//   store.subscribe(["picture", "selected"], ([pic, id]) => …);          // any of several keys
//   store.subscribe((s) => s.session.state, (state) => …, { now: true }); // a derived value
//   store.set({ selected: 3 });  store.update((s) => ({ n: s.n + 1 }));  off();
//
// A listener runs when its slice changes (Object.is; for a list of keys, any one of them), in
// the order the listeners subscribed. A key set to a new object counts as changed even when
// its contents are the same (the pictures of a stream are always new). A listener may set() in
// turn: the listeners then see the newest state, each at most once per change of its slice.
// Errors thrown by a listener reach the caller of set() (the stream reports the picture as not
// shown).

const sameList = (a, b) => a.length === b.length && a.every((x, i) => Object.is(x, b[i]));

function selectorOf(selector) {
  if (typeof selector === "function") return { pick: selector, same: Object.is };
  if (Array.isArray(selector)) return { pick: (s) => selector.map((k) => s[k]), same: sameList };
  return { pick: (s) => s[selector], same: Object.is };
}

export function createStore(initial = {}) {
  let state = { ...initial };
  const subs = [];

  function notify() {
    for (const sub of [...subs]) {
      if (!sub.live) continue;
      const value = sub.pick(state);
      if (sub.same(value, sub.value)) continue;
      const before = sub.value;
      sub.value = value;
      sub.fn(value, before, state);
    }
  }

  const store = {
    /** The current state (read it, do not change it: set() is how it changes). */
    get: () => state,
    /** Merge `patch` into the state and tell the listeners whose slice changed. */
    set(patch) {
      state = { ...state, ...patch };
      notify();
    },
    /** set(fn(state)): a change computed from the current state. */
    update(fn) {
      store.set(fn(state));
    },
    /**
     * Call fn(value, before, state) whenever the selected slice changes: `selector` is a key, a
     * list of keys (value: their values, in order) or a function of the state. With
     * { now: true } fn runs at once with the current value. Returns the unsubscribe function.
     */
    subscribe(selector, fn, { now = false } = {}) {
      const { pick, same } = selectorOf(selector);
      const sub = { pick, same, fn, live: true, value: pick(state) };
      subs.push(sub);
      if (now) fn(sub.value, undefined, state);
      return () => {
        sub.live = false;
        const i = subs.indexOf(sub);
        if (i >= 0) subs.splice(i, 1);
      };
    },
  };
  return store;
}
