/** The page's elements by id (index.html). */

/** The element `#id`; throws naming it when the page has none. */
export function el<T extends HTMLElement>(id: string): T {
  const e = document.getElementById(id);
  if (!e) throw new Error(`the page has no #${id}`);
  return e as T;
}
