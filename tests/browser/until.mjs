// Polls `fn` every `every` ms until it returns something truthy (returned),
// or throws naming `what` after `ms`.
export const until = async (what, fn, ms, every = 200) => {
  const end = Date.now() + ms;
  for (;;) {
    const v = await fn();
    if (v) return v;
    if (Date.now() > end) throw new Error(`timed out waiting for ${what}`);
    await new Promise((r) => setTimeout(r, every));
  }
};
