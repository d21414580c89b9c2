// phasedp serve's page in a real browser: starts the server on a free loopback port, loads the
// page, waits for the phase plane, plays a plan, drags the β slider during a second run and
// checks that the palm's path changed while θ(t) did not, pushes the block and sees the closed
// loop take it back to the goal, takes the two joysticks and sees the
// contact mode change, and saves screenshots.
//
//   node tests/e2e/page.mjs [--binary target/release/phasedp] [--out out/e2e]
import { spawn } from "node:child_process";
import { mkdirSync } from "node:fs";
import { chromium } from "playwright-core";

const arg = (name, fallback) => {
  const k = process.argv.indexOf(name);
  return k > 0 ? process.argv[k + 1] : fallback;
};
const binary = arg("--binary", "target/release/phasedp");
const out = arg("--out", "out/e2e");
mkdirSync(out, { recursive: true });

function fail(why) {
  console.error("e2e: FAILED: " + why);
  process.exitCode = 1;
  throw new Error(why);
}

// The server, on a port the system picks; its first line names the URL.
const server = spawn(binary, ["serve", "--addr", "127.0.0.1:0"], { stdio: ["ignore", "pipe", "inherit"] });
const url = await new Promise((resolve, reject) => {
  let text = "";
  server.stdout.on("data", (d) => {
    text += d;
    const m = text.match(/http:\/\/[0-9.]+:[0-9]+\//);
    if (m) resolve(m[0]);
  });
  server.on("exit", (code) => reject(new Error("the server exited with " + code)));
  setTimeout(() => reject(new Error("no URL from the server in 20 s")), 20000);
});
console.log("e2e: server at " + url);

const browser = await chromium.launch({
  executablePath: "/usr/bin/chromium",
  headless: true,
  args: ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update"],
});
try {
  const page = await browser.newPage({ viewport: { width: 1320, height: 1000 } });
  const errors = [];
  page.on("pageerror", (e) => errors.push(String(e)));
  await page.goto(url);
  // The phase plane is drawn once the cost-to-go arrives.
  await page.waitForFunction(() => document.getElementById("solve-status").textContent.includes("fastest from the start"), null, { timeout: 120000 });
  await page.screenshot({ path: out + "/1-phase-plane.png" });

  const setRange = (id, v) => page.evaluate(([id, v]) => {
    const el = document.getElementById(id);
    el.value = v;
    el.dispatchEvent(new Event("input", { bubbles: true }));
  }, [id, v]);
  const waitDone = () => page.waitForFunction(() => window.phasedp.done !== null, null, { timeout: 60000 });
  const states = () => page.evaluate(() => window.phasedp.states.map((s) => ({ t: s.t, theta: s.theta, plan_theta: s.plan_theta, palm: s.palm, mode: s.mode, control: s.control })));
  await page.selectOption("#speed", "0.5");

  // Run 1: β held at the middle of its interval.
  await setRange("beta", 0.5);
  await page.click("#play");
  await waitDone();
  const first = await states();
  const planOfFirst = await page.evaluate(() => JSON.stringify(window.phasedp.plan.points));
  const done1 = await page.evaluate(() => window.phasedp.done);
  if (!done1.reached_goal) fail("the first run did not reach the goal: " + JSON.stringify(done1));

  // Run 2: drag the β slider from one end to the other while the block tips.
  await page.click("#restart");
  await page.waitForFunction(() => window.phasedp.plan !== null && window.phasedp.states.length > 3, null, { timeout: 30000 });
  const box = await page.locator("#beta").boundingBox();
  const y = box.y + box.height / 2;
  await page.mouse.move(box.x + 2, y);
  await page.mouse.down();
  for (let k = 0; k <= 20; k++) {
    await page.mouse.move(box.x + 2 + (box.width - 4) * k / 20, y);
    await page.waitForTimeout(25);
  }
  await page.mouse.up();
  await waitDone();
  await page.screenshot({ path: out + "/2-beta-dragged.png" });
  const said = await page.textContent("#message");
  if (said) fail("the page shows a message after two plain runs: " + said);
  const second = await states();
  const done2 = await page.evaluate(() => window.phasedp.done);
  if (!done2.reached_goal) fail("the dragged run did not reach the goal: " + JSON.stringify(done2));
  if (second.some((s) => s.mode !== "rolling")) fail("the contact left rolling under β");
  // Compare at matching times (linear between the other run's states).
  const at = (run, t, f) => {
    let k = run.findIndex((s) => s.t >= t);
    if (k <= 0) return f(run[Math.max(k, 0)]);
    const a = run[k - 1], b = run[k], w = (t - a.t) / (b.t - a.t);
    return (1 - w) * f(a) + w * f(b);
  };
  let dPalm = 0;
  for (const s of second) {
    if (s.t > first[first.length - 1].t) break;
    dPalm = Math.max(dPalm, Math.hypot(s.palm[0] - at(first, s.t, (r) => r.palm[0]), s.palm[1] - at(first, s.t, (r) => r.palm[1])));
  }
  // θ(t) against the one plan both runs follow (the same plan: the same samples).
  const plans = await page.evaluate(() => JSON.stringify(window.phasedp.plan.points));
  if (plans !== planOfFirst) fail("the second run followed another plan");
  const dTheta = Math.max(...first.concat(second).map((s) => Math.abs(s.theta - s.plan_theta)));
  console.log(`e2e: dragging β moved the palm's path by up to ${(dPalm * 1000).toFixed(2)} mm; θ(t) stayed within ${dTheta.toExponential(2)} rad of the plan in both runs`);
  if (!(dPalm > 1e-3)) fail("dragging β did not change the palm's path");
  if (!(dTheta < 1e-3)) fail("θ(t) left the plan by " + dTheta + " rad");

  // Run 3: push the block halfway; the closed loop takes it back to the plan.
  await page.click("#restart");
  await page.waitForFunction(() => window.phasedp.plan !== null && window.phasedp.last && window.phasedp.last.t > 0.5 * window.phasedp.plan.duration, null, { timeout: 30000 });
  await page.click("#push");
  await waitDone();
  await page.screenshot({ path: out + "/2-pushed.png" });
  const pushed = await states();
  const done3 = await page.evaluate(() => window.phasedp.done);
  if (!done3.reached_goal) fail("the pushed run did not reach the goal: " + JSON.stringify(done3));
  if (pushed.some((s) => s.mode !== "rolling")) fail("the contact left rolling after the push");
  const kick = Math.max(...pushed.map((s) => Math.abs(s.theta - s.plan_theta)));
  console.log(`e2e: after a push of 0.3 rad/s the block came back to the plan (at most ${kick.toExponential(2)} rad off) and stood`);

  // Run 4: take the two joysticks and push the palm hard to one side.
  await page.selectOption("#speed", "0.25");
  await page.click("#restart");
  await page.waitForFunction(() => window.phasedp.last && window.phasedp.last.t > 0.08, null, { timeout: 30000 });
  await page.click("#joystick");
  await setRange("ax", 1);
  await waitDone();
  await page.waitForTimeout(100);
  const third = await states();
  await page.screenshot({ path: out + "/3-joysticks.png" });
  const modes = new Set(third.map((s) => s.mode));
  console.log("e2e: under the joysticks the contact was " + [...modes].join(", "));
  if (!(modes.has("sliding") || modes.has("separated"))) fail("the joysticks did not make the block slide or fly");
  const modeText = await page.textContent("#mode");
  const status = await page.textContent("#run-status");
  console.log("e2e: mode shows `" + modeText + "`, status `" + status + "`");
  if (!status.includes("did not reach")) fail("the page does not say the joystick run failed: " + status);

  // The reachable sets on demand; the cone at the cursor.
  await page.click("#show-reach");
  await page.waitForFunction(() => window.phasedp.reach !== null, null, { timeout: 120000 });
  const phase = await page.locator("#phase").boundingBox();
  await page.mouse.move(phase.x + phase.width * 0.3, phase.y + phase.height * 0.4);
  await page.waitForTimeout(200);
  await page.screenshot({ path: out + "/4-reach-and-cone.png" });
  // A scenario slider's change to the new cost-to-go on the page, at 512² and 1024² (the page
  // times both of its requests, from the change to the answer it draws).
  await page.click("#show-reach"); // (the funnel asks for a reach as well; leave it out)
  for (const [grid, mu] of [["512", 1.6], ["1024", 1.7]]) {
    await page.selectOption("#grid", grid);
    await page.waitForFunction((n) => window.phasedp.value && window.phasedp.value.scenario.grid.size[0] === n, Number(grid), { timeout: 120000 });
    const t0 = Date.now();
    await page.evaluate((mu) => {
      const el = document.querySelector("input[data-key='contact.friction']");
      el.value = mu;
      el.dispatchEvent(new Event("input", { bubbles: true }));
    }, mu);
    await page.waitForFunction((mu) => window.phasedp.value.scenario.contact.friction === mu, mu, { timeout: 120000 });
    const wall = (Date.now() - t0) / 1000;
    const own = await page.evaluate(() => window.phasedp.lastSolveMs / 1000);
    console.log(`e2e: μ slider → new cost-to-go drawn at ${grid}²: ${wall.toFixed(2)} s (the requests ${own.toFixed(2)} s, after the page's 0.25 s pause for more slider movement)`);
  }
  if (errors.length) fail("errors on the page: " + errors.join("; "));
  console.log("e2e: passed; screenshots in " + out);
} finally {
  await browser.close();
  server.kill("SIGINT");
  const code = await new Promise((resolve) => server.on("exit", resolve));
  if (code !== 0) {
    console.error("e2e: the server exited with " + code + " after SIGINT");
    process.exitCode = 1;
  }
}
